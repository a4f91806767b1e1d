"""A posed video and its aligned CADs in the rerun viewer (``vid2cad-fg view``; the optional
``viewer`` extra: ``pip install -e ".[viewer]"``).

Entities: ``world/objects/<id>_<class>`` (the placed CAD mesh, from the first frame that saw
the object), ``world/gt/<i>_<class>`` (ground truth, grey, static), ``world/camera`` (the
camera pose and pinhole per frame) with ``world/camera/image`` (the frame) and
``world/camera/image/detections`` (its detection boxes); the timeline ``frame`` is the frame
index. A recording can be written to an ``.rrd`` file instead of a viewer, atomically: it
streams into a temporary file beside the target (frames are read lazily, while it is written),
renamed onto the target by :func:`close`; a recording that is never closed (an unreadable
frame) leaves no file (:func:`saved_recording` removes it at once, else it goes at exit).
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..core.errors import OutputError, Vid2CadError
from ..core.types import Detection, ObjectPose
from ..io.json_io import commit_staged, remove_orphans, staging_path
from .glb import GT_RGBA, node_name
from .meshes import MeshLibrary, colour, placed_vertices
from .overlay import OverlayFrame

TIMELINE = "frame"


def require_rerun():
    """The ``rerun`` module; a one-line Vid2CadError naming the extra when it is missing."""
    return _rerun()


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise Vid2CadError("view needs rerun: pip install -e \".[viewer]\" (rerun-sdk)") from None
    return rr


_STAGED: dict[int, tuple[object, Path, Path]] = {}
"""id(recording) -> (recording, temporary file, target) of the recordings being saved."""


def recording(save: Path | None = None):
    """A rerun recording stream that writes ``save`` (an .rrd file, whole once :func:`close`
    returns), else spawns a viewer."""
    rr = _rerun()
    rec = rr.RecordingStream("vid2cad-fg")
    if save is None:
        rec.spawn()
        return rec
    save = Path(save)
    try:
        save.parent.mkdir(parents=True, exist_ok=True)
        remove_orphans(save)
        tmp = staging_path(save)
        rec.save(str(tmp))
    except (OSError, RuntimeError) as exc:
        raise OutputError(f"{save}: cannot write: {exc}") from None
    _STAGED[id(rec)] = (rec, tmp, save)
    weakref.finalize(rec, _remove, tmp)     # never closed: gone at exit (a no-op once renamed)
    return rec


@contextmanager
def saved_recording(save: Path | None = None) -> Iterator:
    """:func:`recording` for a ``with`` block: closed (the .rrd in place) when the block
    succeeds, discarded (no file left) when it raises."""
    rec = recording(save)
    try:
        yield rec
    except BaseException:
        discard(rec)
        raise
    close(rec)


def log_objects(rec, objects: Sequence[ObjectPose], library: MeshLibrary,
                gt: Sequence[ObjectPose] = ()) -> None:
    """Each object's placed mesh from its first frame on (static when it has no ``frames``),
    and the ground truth as static grey meshes."""
    rr = _rerun()
    for i, obj in enumerate(objects):
        mesh = library.mesh(obj.cad_id)
        rgb = np.tile(np.array(colour(obj.id if isinstance(obj.id, int) else i)),
                      (len(mesh.vertices), 1))
        frames = obj.extra.get("frames") or []
        if frames:
            rec.set_time(TIMELINE, sequence=int(min(frames)))
        rec.log(f"world/objects/{node_name(obj, i)}",
                rr.Mesh3D(vertex_positions=placed_vertices(obj, mesh),
                          triangle_indices=mesh.faces, vertex_colors=rgb),
                static=not frames)
    for i, obj in enumerate(gt):
        mesh = library.mesh(obj.cad_id)
        rec.log(f"world/gt/{i}_{obj.cls}".replace(" ", "_"),
                rr.Mesh3D(vertex_positions=placed_vertices(obj, mesh),
                          triangle_indices=mesh.faces,
                          vertex_colors=np.tile(np.array(GT_RGBA[:3]), (len(mesh.vertices), 1))),
                static=True)


def log_frames(rec, frames: Iterable[OverlayFrame],
               boxes: dict[int, list[Detection]] | None = None, jpeg_quality: int = 85) -> int:
    """Per frame (timeline ``frame`` = its index): camera pose, pinhole, JPEG-compressed image
    and detection boxes. Returns the number of frames logged."""
    rr = _rerun()
    n = 0
    for f in frames:
        rec.set_time(TIMELINE, sequence=int(f.index))
        c2w = f.camera.camera_to_world
        rec.log("world/camera", rr.Transform3D(translation=c2w[:3, 3], mat3x3=c2w[:3, :3]))
        rec.log("world/camera/image", rr.Pinhole(image_from_camera=f.camera.K,
                                                 width=f.camera.width, height=f.camera.height))
        rec.log("world/camera/image", rr.Image(f.image).compress(jpeg_quality=jpeg_quality))
        dets = (boxes or {}).get(f.index, [])
        rec.log("world/camera/image/detections",
                rr.Boxes2D(array=np.array([d.box for d in dets]).reshape(-1, 4),
                           array_format=rr.Box2DFormat.XYXY,
                           labels=[f"{d.cls} {d.score:.2f}" for d in dets]))
        n += 1
    return n


def close(rec) -> None:
    """Flush a recording; one being saved is closed and renamed onto its target (the whole
    .rrd appears at once).

    Raises:
        OutputError: the rename fails.
    """
    rec.flush()
    staged = _STAGED.pop(id(rec), None)
    if staged is not None:
        rec.disconnect()                    # closes the file (with its footer)
        commit_staged(staged[1], staged[2])


def discard(rec) -> None:
    """Abandon a recording being saved: close it and remove its temporary file."""
    staged = _STAGED.pop(id(rec), None)
    if staged is not None:
        rec.disconnect()
        _remove(staged[1])


def _remove(path: Path) -> None:
    """Remove ``path`` if it exists (best effort)."""
    try:
        Path(path).unlink(missing_ok=True)
    except OSError:
        pass
