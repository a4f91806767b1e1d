"""A small CPU renderer for synthetic rooms: RGB frames of a :class:`SynthVideo`.

The room (floor, four walls, ceiling) is ray-cast analytically per pixel (the camera is inside
the box); the objects' render meshes are rasterised with the numpy z-buffer of
:mod:`vid2cad_fg.kit.synth.visibility` at full image resolution, after clipping every triangle to
the near plane, and depth-tested against the room. Shading is flat Lambert under a fixed
light plus a head-light term. Every class has its own pair of colours (the base of an object,
its lower 30 %, gets the second one) and every object a deterministic colour jitter, so the
classes can be told apart; the floor has planks or tiles, the walls a plain paint.
Deterministic: the same scene, pose and :class:`Style` give the same image. :func:`augment`
adds optional blur, noise, colour and JPEG artefacts for training.
"""

from __future__ import annotations

import colorsys
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .room import Room, SynthObject
from .visibility import rasterize

__all__ = ["CLASS_COLOURS", "Style", "augment", "default_style", "random_style", "render",
           "render_frames", "world_meshes", "write_scannet"]

NEAR = 0.02                                   # metres: triangles are clipped to z >= NEAR
LIGHT = np.array([0.35, 0.55, 1.0]) / np.linalg.norm([0.35, 0.55, 1.0])   # world, z up
BASE_SHARE = 0.3                              # lower share of an object's height: 2nd colour
CLASS_COLOURS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "bathtub": ((0.93, 0.93, 0.96), (0.55, 0.75, 0.85)),
    "bookshelf": ((0.55, 0.33, 0.17), (0.35, 0.20, 0.10)),
    "cabinet": ((0.80, 0.62, 0.38), (0.55, 0.40, 0.22)),
    "chair": ((0.80, 0.15, 0.12), (0.20, 0.20, 0.22)),
    "display": ((0.08, 0.08, 0.10), (0.45, 0.45, 0.50)),
    "sofa": ((0.20, 0.35, 0.75), (0.12, 0.18, 0.40)),
    "table": ((0.85, 0.72, 0.45), (0.40, 0.28, 0.15)),
    "trashbin": ((0.25, 0.65, 0.30), (0.15, 0.40, 0.18)),
    "bed": ((0.95, 0.90, 0.78), (0.50, 0.30, 0.35)),
    "lamp": ((0.98, 0.85, 0.30), (0.30, 0.30, 0.30)),
    "plant": ((0.15, 0.55, 0.12), (0.60, 0.30, 0.20)),
    "nightstand": ((0.60, 0.25, 0.45), (0.40, 0.15, 0.30)),
}
"""class -> (main, base) RGB in [0, 1]; other classes get colours hashed from the name."""


@dataclass(frozen=True)
class Style:
    """Colours of one scene (RGB in [0, 1]).

    Attributes:
        floor: (2, 3) the two tones of the floor pattern; pattern: ``planks`` or ``tiles``;
        tile: pattern period in metres.
        walls: (4, 3) paint of the walls at x = x0, y = y0, x = x1, y = y1; ceiling: (3,).
        objects: (N, 2, 3) main and base colour of every object.
        light: (3,) unit light direction (world, towards the light).
    """

    floor: np.ndarray
    pattern: str
    tile: float
    walls: np.ndarray
    ceiling: np.ndarray
    objects: np.ndarray
    light: np.ndarray


def _seed_of(room: Room, objects: Sequence[SynthObject]) -> int:
    text = repr(np.round(room.size, 4).tolist()) + "".join(
        f"{o.cad_id}{np.round(o.t, 4).tolist()}" for o in objects)
    return zlib.crc32(text.encode("utf-8"))


def class_colours(cls: str) -> np.ndarray:
    """(2, 3) main and base colour of a class."""
    if cls in CLASS_COLOURS:
        return np.array(CLASS_COLOURS[cls], dtype=float)
    hue = (zlib.crc32(cls.encode("utf-8")) % 360) / 360.0
    return np.array([colorsys.hsv_to_rgb(hue, 0.6, 0.8), colorsys.hsv_to_rgb(hue, 0.6, 0.4)])


def _jitter(rng: np.random.Generator, rgb: np.ndarray, amount: float) -> np.ndarray:
    """(..., 3) colours with hue / saturation / value jitter of relative size ``amount``."""
    out = []
    for c in np.atleast_2d(rgb):
        h, s, v = colorsys.rgb_to_hsv(*np.clip(c, 0, 1))
        h = (h + rng.normal(0, 0.04 * amount)) % 1.0
        s = np.clip(s * np.exp(rng.normal(0, 0.25 * amount)), 0, 1)
        v = np.clip(v * np.exp(rng.normal(0, 0.2 * amount)), 0.03, 1)
        out.append(colorsys.hsv_to_rgb(h, s, v))
    return np.array(out).reshape(np.shape(rgb))


def random_style(rng: np.random.Generator, objects: Sequence[SynthObject],
                 amount: float = 1.0) -> Style:
    """A random :class:`Style` (``amount`` scales every jitter; 1 is the training default)."""
    wall = _jitter(rng, np.array([0.82, 0.80, 0.74]), 2.0 * amount)
    walls = np.stack([_jitter(rng, wall, 0.3 * amount) for _ in range(4)])
    floor0 = _jitter(rng, np.array([0.55, 0.42, 0.30]) if rng.random() < 0.6
                     else np.array([0.65, 0.65, 0.62]), 2.0 * amount)
    floor = np.stack([floor0, np.clip(floor0 * rng.uniform(0.75, 0.95), 0, 1)])
    objs = np.stack([_jitter(rng, class_colours(o.cls), amount) for o in objects]) \
        if len(objects) else np.zeros((0, 2, 3))
    light = LIGHT + rng.normal(0, 0.25 * amount, 3)
    light[2] = abs(light[2]) + 0.3
    return Style(floor, "planks" if rng.random() < 0.6 else "tiles",
                 float(rng.uniform(0.15, 0.6)), walls, _jitter(rng, np.full(3, 0.92), 0.3),
                 objs, light / np.linalg.norm(light))


def default_style(room: Room, objects: Sequence[SynthObject]) -> Style:
    """The deterministic style of a scene (seeded by its room size and objects)."""
    return random_style(np.random.default_rng(_seed_of(room, objects)), objects, 0.6)


def world_meshes(objects: Sequence[SynthObject]) -> list[tuple[np.ndarray, np.ndarray, bool]]:
    """Per object: (V, 3) world vertices of its render mesh, (F, 3) faces, closed flag."""
    out = []
    for o in objects:
        if o.model is not None:
            v, f, closed = o.model.mesh_vertices, o.model.mesh_faces, o.model.closed
        else:
            v, f, closed = _box_mesh(o.verts.min(0), o.verts.max(0))
        out.append((o.t + np.asarray(v) @ (o.R * o.s).T, np.asarray(f), closed))
    return out


def _box_mesh(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    return lo + corners * (hi - lo), faces, True


def render(scene, K: np.ndarray, camera_to_world: np.ndarray, width: int, height: int,
           style: Style | None = None) -> np.ndarray:
    """Render one frame of a synthetic room.

    Parameters
    ----------
    scene : a :class:`~vid2cad_fg.kit.synth.simulate.SynthVideo`, or a ``(room, objects)`` pair.
    K : (3, 3) intrinsics in pixels of the ``width`` x ``height`` image.
    camera_to_world : (4, 4) OpenCV camera-to-world pose (inside the room).
    width, height : image size in pixels.
    style : colours; None: :func:`default_style` of the scene.

    Returns
    -------
    (height, width, 3) uint8 RGB image.
    """
    room, objects = (scene.room, scene.objects) if hasattr(scene, "room") else scene
    style = style or default_style(room, objects)
    T_cw = np.linalg.inv(np.asarray(camera_to_world, dtype=float))
    K = np.asarray(K, dtype=float)
    rgb, depth = _room_layer(room, style, K, camera_to_world, width, height)
    _object_layer(rgb, depth, objects, style, K, T_cw)
    return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)


# --- the room ------------------------------------------------------------------------------

def _room_layer(room: Room, style: Style, K: np.ndarray, T_wc: np.ndarray, width: int,
                height: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float colour and (H, W) camera depth of the room's inside surfaces."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1],
                         np.ones_like(u)], -1)                     # z = 1: t is the depth
    d = rays_cam @ np.asarray(T_wc)[:3, :3].T
    eye = np.asarray(T_wc)[:3, 3]
    lo, hi = room.origin, room.origin + room.size
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = np.where(d > 0, (hi - eye) / d, np.inf)
        t_lo = np.where(d < 0, (lo - eye) / d, np.inf)
    t_all = np.concatenate([t_lo, t_hi], -1)                       # (H, W, 6)
    t_all = np.where(t_all > 1e-6, t_all, np.inf)
    face = np.argmin(t_all, -1)                                    # 0-2 low x/y/z, 3-5 high
    t = np.take_along_axis(t_all, face[..., None], -1)[..., 0]
    t = np.where(np.isfinite(t), t, 1e3)
    p = eye + d * t[..., None]
    colour = _room_colour(style, face, p, room)
    normal = np.zeros((6, 3))
    normal[np.arange(3), np.arange(3)] = 1.0
    normal[3 + np.arange(3), np.arange(3)] = -1.0
    n = normal[face]
    view = -d / np.linalg.norm(d, axis=-1, keepdims=True)
    shade = 0.45 + 0.35 * np.clip(n @ style.light, 0, 1) + 0.2 * np.abs((n * view).sum(-1))
    falloff = 1.0 / (1.0 + 0.03 * t)
    return colour * (shade * falloff)[..., None], t


def _room_colour(style: Style, face: np.ndarray, p: np.ndarray, room: Room) -> np.ndarray:
    """(H, W, 3) albedo of the room surfaces hit at world points ``p``."""
    wall_of = np.array([0, 1, 0, 2, 3, 0])          # face -> wall index (floor/ceiling: n/a)
    out = style.walls[wall_of[face]]
    floor = face == 2
    q = (p[..., :2] - room.origin[:2]) / style.tile
    if style.pattern == "planks":
        row = np.floor(q[..., 1] * 2.0)
        stagger = np.floor(q[..., 0] * 0.5 + 0.37 * row)
        tone = ((row + stagger) % 2).astype(int)
        seam = (np.abs(q[..., 1] * 2.0 - np.round(q[..., 1] * 2.0)) < 0.04)
    else:
        tone = ((np.floor(q[..., 0]) + np.floor(q[..., 1])) % 2).astype(int)
        seam = (np.abs(q - np.round(q)) < 0.02).any(-1)
    fl = style.floor[tone] * np.where(seam, 0.7, 1.0)[..., None]
    out = np.where(floor[..., None], fl, out)
    out = np.where((face == 5)[..., None], style.ceiling, out)
    skirting = (face != 2) & (face != 5) & (p[..., 2] - room.floor < 0.08)
    return np.where(skirting[..., None], out * 0.6, out)


# --- the objects ---------------------------------------------------------------------------

def _object_layer(rgb: np.ndarray, depth: np.ndarray, objects: Sequence[SynthObject],
                  style: Style, K: np.ndarray, T_cw: np.ndarray) -> None:
    """Rasterise every object into ``rgb`` (H, W, 3) where it is nearer than ``depth``."""
    if not len(objects):
        return
    height, width = depth.shape
    cam, colour = _camera_triangles(objects, style, T_cw)
    if not len(cam):
        return
    uvw = cam @ K.T
    xy = uvw[..., :2] / uvw[..., 2:3]
    cells, z, tri = rasterize(xy, cam[..., 2], width, height)
    front = z < depth.reshape(-1)[cells]
    cells, z, tri = cells[front], z[front], tri[front]
    order = np.lexsort((z, cells))
    c = cells[order]
    first = np.ones(len(c), bool)
    first[1:] = c[1:] != c[:-1]
    win = order[first]
    rgb.reshape(-1, 3)[cells[win]] = colour[tri[win]]


def _camera_triangles(objects: Sequence[SynthObject], style: Style,
                      T_cw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) camera-frame triangles (near-clipped, back faces culled for closed meshes)
    and (F, 3) their shaded colours."""
    tris, cols = [], []
    for i, (verts, faces, closed) in enumerate(world_meshes(objects)):
        world = verts[faces]                                        # (F, 3, 3)
        n = np.cross(world[:, 1] - world[:, 0], world[:, 2] - world[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        cam = world @ T_cw[:3, :3].T + T_cw[:3, 3]
        facing = np.einsum("ij,ij->i", n @ T_cw[:3, :3].T, cam[:, 0])
        keep = facing < 0 if closed else np.ones(len(cam), bool)
        albedo = _albedo(objects[i], style.objects[i], world)
        view = np.abs(facing) / np.maximum(np.linalg.norm(cam[:, 0], axis=1), 1e-9)
        shade = 0.35 + 0.45 * np.clip(n @ style.light, 0, 1) + 0.25 * view
        if not closed:
            shade = 0.35 + 0.45 * np.abs(n @ style.light) + 0.25 * view
        tris.append(cam[keep])
        cols.append((albedo * shade[:, None])[keep])
    cam, colour = np.concatenate(tris), np.concatenate(cols)
    return _clip_near(cam, colour)


def _albedo(obj: SynthObject, colours: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(F, 3) per-triangle albedo: the base colour for the lower part of the object."""
    up = obj.R[:, 1]
    h = world.mean(1) @ up
    lo, hi = h.min(), h.max()
    base = h < lo + BASE_SHARE * max(hi - lo, 1e-9)
    return np.where(base[:, None], colours[1], colours[0])


def _clip_near(tri: np.ndarray, colour: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip (F, 3, 3) camera triangles to ``z >= NEAR``; (F', 3, 3) and (F', 3) colours."""
    behind = tri[..., 2] < NEAR
    nb = behind.sum(1)
    parts = [tri[nb == 0]]
    cparts = [colour[nb == 0]]
    for count in (1, 2):
        sel = np.flatnonzero(nb == count)
        if not len(sel):
            continue
        t = tri[sel]
        # roll each triangle so that the odd vertex (alone behind / alone in front) is first
        odd = np.argmax(behind[sel] if count == 1 else ~behind[sel], axis=1)
        idx = (odd[:, None] + np.arange(3)) % 3
        t = np.take_along_axis(t, idx[..., None], 1)
        a, b, c = t[:, 0], t[:, 1], t[:, 2]
        ab, ac = _cut(a, b), _cut(a, c)
        if count == 1:                       # a behind: quad ab, b, c, ac
            new = np.concatenate([np.stack([ab, b, c], 1), np.stack([ab, c, ac], 1)])
            parts.append(new)
            cparts.append(np.concatenate([colour[sel], colour[sel]]))
        else:                                # only a in front: triangle a, ab, ac
            parts.append(np.stack([a, ab, ac], 1))
            cparts.append(colour[sel])
    return np.concatenate(parts), np.concatenate(cparts)


def _cut(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(F, 3) points where the segments p-q cross the plane z = NEAR."""
    s = (NEAR - p[:, 2]) / (q[:, 2] - p[:, 2])
    return p + s[:, None] * (q - p)


# --- augmentation --------------------------------------------------------------------------

def augment(image: np.ndarray, rng: np.random.Generator, strength: float = 1.0) -> np.ndarray:
    """Photometric augmentation of an (H, W, 3) uint8 RGB image (same shape and dtype).

    Random brightness / contrast / per-channel gain, Gaussian blur, Gaussian noise and JPEG
    re-encoding, each scaled by ``strength``.
    """
    import cv2

    x = image.astype(np.float32)
    gain = np.exp(rng.normal(0, 0.08 * strength, 3)) * np.exp(rng.normal(0, 0.15 * strength))
    x = (x - 128.0) * np.exp(rng.normal(0, 0.12 * strength)) + 128.0
    x = x * gain.astype(np.float32)
    if rng.random() < 0.5 * strength:
        x = cv2.GaussianBlur(x, (0, 0), float(rng.uniform(0.3, 1.2)))
    x = x + rng.normal(0, rng.uniform(0, 6.0 * strength), x.shape).astype(np.float32)
    out = np.clip(x, 0, 255).astype(np.uint8)
    if rng.random() < 0.5 * strength:
        ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY,
                                                        int(rng.integers(60, 95))])
        if ok:
            out = np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])
    return out


def render_frames(video, width: int | None = None, height: int | None = None,
                  frames: Sequence[int] | None = None, style: Style | None = None
                  ) -> list[np.ndarray]:
    """Render frames of a :class:`~vid2cad_fg.kit.synth.simulate.SynthVideo` at its camera.

    Parameters
    ----------
    video : the video (its ``camera`` gives K and the size).
    width, height : another image size (same field of view); default the camera's.
    frames : positions in ``video.poses`` (default all).
    style : colours (default :func:`default_style`).

    Returns
    -------
    One (H, W, 3) uint8 RGB image per frame.
    """
    cam = video.camera
    if width is not None or height is not None:
        cam = cam.resized(width or cam.width, height or cam.height)
    style = style or default_style(video.room, video.objects)
    idx = range(len(video.poses)) if frames is None else frames
    return [render(video, cam.K, video.poses[k], cam.width, cam.height, style) for k in idx]


def write_scannet(video, folder, quality: int = 85, cad_source=None) -> list[str]:
    """Write a video as a ScanNet scene folder; returns the written paths (relative).

    ``color/<i>.jpg`` (the rendered frames, JPEG ``quality``), ``pose/<i>.txt`` (4x4
    camera-to-world), ``intrinsic/intrinsic_color.txt`` (4x4), ``scene.json`` (the ground
    truth, ``t`` = CAD origin), and, when ``cad_source`` (the folder the video's CAD files
    were generated into) is given, ``cads/<name>.obj`` of the models the scene uses plus
    ``cad_models.json`` (a ``cad_models`` list with paths relative to ``folder``).
    ``<i>`` is the frame's index in the dense trajectory.
    """
    import json
    import shutil
    from pathlib import Path

    import cv2

    root = Path(folder)
    for sub in ("color", "pose", "intrinsic"):
        (root / sub).mkdir(parents=True, exist_ok=True)
    written = []
    for image, index, pose in zip(render_frames(video), video.frame_indices, video.poses):
        cv2.imwrite(str(root / "color" / f"{int(index)}.jpg"), image[..., ::-1],
                    [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        np.savetxt(root / "pose" / f"{int(index)}.txt", pose, fmt="%.9f")
        written += [f"color/{int(index)}.jpg", f"pose/{int(index)}.txt"]
    K4 = np.eye(4)
    K4[:3, :3] = video.camera.K
    np.savetxt(root / "intrinsic" / "intrinsic_color.txt", K4, fmt="%.6f")
    (root / "scene.json").write_text(json.dumps(video.scene, indent=1))
    written += ["intrinsic/intrinsic_color.txt", "scene.json"]
    if cad_source is not None:
        used = {o["cad_id"] for o in video.scene["objects"]}
        entries = [dict(e) for e in video.detections["cad_models"] if e["id"] in used]
        (root / "cads").mkdir(exist_ok=True)
        for e in entries:
            shutil.copyfile(Path(cad_source) / e["path"], root / "cads" / Path(e["path"]).name)
            e["path"] = f"cads/{Path(e['path']).name}"
            written.append(e["path"])
        (root / "cad_models.json").write_text(json.dumps(entries, indent=1))
        written.append("cad_models.json")
    return written
