"""The aligned CADs drawn over the video frames (``vid2cad-fg overlay``).

Each object is projected with the frame's own camera (OpenCV convention) as a filled,
half-transparent silhouette or as the mesh's edges, in a colour per object id, labelled
``id class`` at its projected box centre. Detection boxes and ground-truth wireframes can be
drawn on top. Images are (H, W, 3) uint8 RGB throughout.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..core.errors import InputError, OutputError
from ..core.types import Camera, Detection, ObjectPose
from ..io.json_io import atomic_output, write_bytes_atomic
from .meshes import Mesh, MeshLibrary, colour, placed_vertices

log = logging.getLogger(__name__)

NEAR = 0.05            # metres: geometry nearer to the camera than this is not drawn
ALPHA = 0.45           # opacity of a silhouette
GT_COLOUR = (255, 255, 255)
BOX_COLOUR = (255, 230, 0)
STYLES = ("silhouette", "wireframe")
_LIMIT = 1.0e5         # pixel coordinates are clipped to +-this before drawing (cv2 is int32)


@dataclass
class Style:
    """What :func:`draw_frame` draws.

    Attributes:
        mode: ``silhouette`` or ``wireframe``.
        labels: write ``id class`` at each object's projected box centre.
        thickness: line width in pixels (scaled up for large images by the caller).
    """

    mode: str = "silhouette"
    labels: bool = True
    thickness: int = 2


def to_camera(points: np.ndarray, camera: Camera) -> np.ndarray:
    """(N, 3) world points in the camera frame of ``camera``."""
    T = camera.world_to_camera
    return points @ T[:3, :3].T + T[:3, 3]


def pixels(cam_points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates of (N, 3) camera-frame points with positive depth."""
    uv = cam_points @ K.T
    return np.clip(uv[:, :2] / uv[:, 2:3], -_LIMIT, _LIMIT)


def draw_frame(image: np.ndarray, camera: Camera, objects: Sequence[ObjectPose],
               library: MeshLibrary, style: Style | None = None,
               boxes: Sequence[Detection] = (), gt: Sequence[ObjectPose] = ()) -> np.ndarray:
    """One overlay image: ``objects`` (far ones first), then ``gt`` and ``boxes`` on top.

    Args:
        image: (H, W, 3) uint8 RGB frame (not modified).
        camera: the frame's camera.
        objects: the aligned objects; object ``i``'s colour comes from its ``id`` (else ``i``).
        library: meshes by ``cad_id``.
        boxes: this frame's detections, drawn as boxes with ``class score``.
        gt: ground-truth objects, drawn as white wireframes.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    style = style or Style()
    out = np.ascontiguousarray(image, dtype=np.uint8).copy()
    placed = [(o, _colour_of(o, i), to_camera(placed_vertices(o, library.mesh(o.cad_id)),
                                               camera)) for i, o in enumerate(objects)]
    placed.sort(key=lambda p: -float(np.mean(p[2][:, 2])))
    for obj, rgb, verts in placed:
        mesh = library.mesh(obj.cad_id)
        if style.mode == "wireframe":
            _wireframe(out, verts, mesh, camera.K, rgb, style.thickness)
        else:
            _silhouette(out, verts, mesh, camera.K, rgb, style.thickness)
    for obj in gt:
        verts = to_camera(placed_vertices(obj, library.mesh(obj.cad_id)), camera)
        _wireframe(out, verts, library.mesh(obj.cad_id), camera.K, GT_COLOUR, 1)
    for det in boxes:
        _box(out, det, style.thickness)
    if style.labels:
        for obj, rgb, verts in placed:
            _label(out, _centre(obj, verts, camera), f"{_name(obj)} {obj.cls}", rgb)
    return out


def _colour_of(obj: ObjectPose, i: int) -> tuple[int, int, int]:
    return colour(obj.id if isinstance(obj.id, int) else i)


def _name(obj: ObjectPose) -> str:
    return "?" if obj.id is None else str(obj.id)


def _silhouette(out: np.ndarray, verts: np.ndarray, mesh: Mesh, K: np.ndarray,
                rgb: tuple[int, int, int], thickness: int) -> None:
    """Fill the faces in front of the near plane, blend, and outline the union."""
    faces = mesh.faces[np.all(verts[mesh.faces, 2] > NEAR, axis=1)]
    if not len(faces):
        return
    uv = pixels(np.where(verts[:, 2:3] > NEAR, verts, NEAR), K)
    mask = np.zeros(out.shape[:2], np.uint8)
    for tri in np.round(uv[faces] * 16).astype(np.int32):   # one by one: fillPoly is even-odd
        cv2.fillConvexPoly(mask, tri, 255, cv2.LINE_8, 4)
    inside = mask > 0
    if not inside.any():
        return
    tint = np.array(rgb, dtype=float)
    out[inside] = ((1 - ALPHA) * out[inside] + ALPHA * tint).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, rgb, thickness, cv2.LINE_AA)


def _wireframe(out: np.ndarray, verts: np.ndarray, mesh: Mesh, K: np.ndarray,
               rgb: tuple[int, int, int], thickness: int) -> None:
    """Draw the mesh edges, each clipped to the near plane."""
    a, b = verts[mesh.edges[:, 0]], verts[mesh.edges[:, 1]]
    keep = (a[:, 2] > NEAR) | (b[:, 2] > NEAR)
    a, b = a[keep], b[keep]
    if not len(a):
        return
    a, b = _clip_near(a, b), _clip_near(b, a)
    seg = np.stack([pixels(a, K), pixels(b, K)], axis=1)
    cv2.polylines(out, list(np.round(seg * 16).astype(np.int32)), False, rgb, thickness,
                  cv2.LINE_AA, 4)


def _clip_near(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(N, 3) ``p`` moved along ``p -> q`` onto the near plane where ``p`` is behind it."""
    behind = p[:, 2] <= NEAR
    if not behind.any():
        return p
    f = (NEAR - p[behind, 2]) / (q[behind, 2] - p[behind, 2])
    p = p.copy()
    p[behind] = p[behind] + f[:, None] * (q[behind] - p[behind])
    p[behind, 2] = NEAR + 1e-9
    return p


def _centre(obj: ObjectPose, verts: np.ndarray, camera: Camera) -> np.ndarray | None:
    """Pixel of the object's box centre, or None when it is behind the camera."""
    if "box_centre" in obj.extra:
        c = to_camera(np.asarray(obj.extra["box_centre"], dtype=float)[None], camera)[0]
    else:
        c = (verts.min(axis=0) + verts.max(axis=0)) / 2.0   # camera-frame box of the mesh
    return pixels(c[None], camera.K)[0] if c[2] > NEAR else None


def _label(out: np.ndarray, at: np.ndarray | None, text: str, rgb: tuple[int, int, int]) -> None:
    """``text`` on a dark background centred at pixel ``at`` (skipped outside the image)."""
    h, w = out.shape[:2]
    if at is None or not (0 <= at[0] < w and 0 <= at[1] < h):
        return
    scale = max(0.4, h / 900.0)
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = int(at[0] - tw / 2), int(at[1] + th / 2)
    cv2.rectangle(out, (x - 2, y - th - 2), (x + tw + 2, y + base), (0, 0, 0), -1)
    cv2.putText(out, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, rgb, 1, cv2.LINE_AA)


def _box(out: np.ndarray, det: Detection, thickness: int) -> None:
    """A detection's box and ``class score`` above it."""
    x0, y0, x1, y1 = np.clip(np.round(det.box), -_LIMIT, _LIMIT).astype(int)
    cv2.rectangle(out, (x0, y0), (x1, y1), BOX_COLOUR, max(1, thickness - 1), cv2.LINE_AA)
    scale = max(0.35, out.shape[0] / 1100.0)
    cv2.putText(out, f"{det.cls} {det.score:.2f}", (x0 + 2, max(y0 - 4, 10)),
                cv2.FONT_HERSHEY_SIMPLEX, scale, BOX_COLOUR, 1, cv2.LINE_AA)


@dataclass
class OverlayFrame:
    """A frame to draw on: its index, (H, W, 3) uint8 RGB image and camera."""

    index: int
    image: np.ndarray
    camera: Camera


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) RGB image as PNG, atomically
    (:func:`~vid2cad_fg.io.json_io.write_bytes_atomic`: a per-process temporary file, then
    rename)."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise OutputError(f"{path}: cannot encode PNG")
    return write_bytes_atomic(path, data.tobytes())


def write_overlays(frames: Iterable[OverlayFrame], objects: Sequence[ObjectPose],
                   library: MeshLibrary, out_dir: Path, style: Style | None = None,
                   boxes: dict[int, list[Detection]] | None = None,
                   gt: Sequence[ObjectPose] = ()) -> list[Path]:
    """Draw every frame and write ``out_dir/<index:06d>.png``; returns the paths in order.

    ``boxes`` maps a frame index to that frame's detections (frames not in it get none).
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create folder: {exc.strerror or exc}") from None
    paths = []
    for f in frames:
        image = draw_frame(f.image, f.camera, objects, library, style,
                           (boxes or {}).get(f.index, ()), gt)
        paths.append(write_png(out_dir / f"{f.index:06d}.png", image))
    return paths


def write_video(pngs: Sequence[Path], path: Path, fps: float = 5.0) -> Path:
    """An MP4 (``mp4v``) of the PNGs in order, through OpenCV's VideoWriter, written
    atomically (:func:`~vid2cad_fg.io.json_io.atomic_output`: nothing at ``path`` and no
    temporary file left when a frame fails).

    Raises:
        InputError: no images. OutputError: a PNG cannot be read, or OpenCV cannot open the
        writer.
    """
    if not pngs:
        raise InputError(None, "overlay", "at least one frame to write a video of", "none")
    h, w = _read_png(pngs[0]).shape[:2]
    with atomic_output(path, suffix=Path(path).suffix) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise OutputError(f"{path}: OpenCV cannot write an mp4v video here")
        try:
            for p in pngs:
                frame = _read_png(p)
                writer.write(frame if frame.shape[:2] == (h, w) else cv2.resize(frame, (w, h)))
        finally:
            writer.release()
    return path


def _read_png(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 BGR of an image file; OutputError when it cannot be read."""
    image = cv2.imread(str(path))
    if image is None:
        raise OutputError(f"{path}: cannot read the overlay image back")
    return image


def video_frames(frames: Iterable) -> Iterable[OverlayFrame]:
    """:class:`OverlayFrame` s of :func:`vid2cad_fg.io.video_reader.open_video` frames, read lazily."""
    from ..core.geometry import rigid_inverse

    for f in frames:
        camera = Camera(np.asarray(f.K, dtype=float), int(f.width), int(f.height),
                        rigid_inverse(np.asarray(f.camera_to_world, dtype=float)))
        yield OverlayFrame(int(f.index), f.load(), camera)
