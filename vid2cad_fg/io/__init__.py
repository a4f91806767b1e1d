"""Reading and writing the interchange files of docs/formats.md (detections, scene, alignments)."""

from ..core.types import (
    BOX_KINDS,
    SYMMETRIES,
    CadModelRef,
    Camera,
    Detection,
    DetectionSet,
    Frame,
    ObjectPose,
    Scene,
)
from .detections import (
    detections_at,
    load_detections,
    parse_detections,
    parse_frame,
    parse_header,
)
from .json_io import read_json, write_json_atomic
from .scene import load_scene, parse_scene, scene_to_json, write_scene

__all__ = [
    "BOX_KINDS",
    "SYMMETRIES",
    "CadModelRef",
    "Camera",
    "Detection",
    "DetectionSet",
    "Frame",
    "ObjectPose",
    "Scene",
    "detections_at",
    "load_detections",
    "load_scene",
    "parse_detections",
    "parse_frame",
    "parse_header",
    "parse_scene",
    "read_json",
    "scene_to_json",
    "write_json_atomic",
    "write_scene",
]
