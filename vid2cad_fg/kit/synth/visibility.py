"""Occlusion and truncation from a coarse z-buffer of the objects' meshes.

Every object's render mesh is rasterised (numpy, no OpenGL) into a low-resolution depth buffer
about :data:`RASTER_WIDTH` cells wide that extends :data:`CANVAS_MARGIN` of the image beyond
each border, so the part of an object outside the image is counted too. Per object this gives
its projected area, the fraction of it inside the image, the fraction of that hidden by
nearer objects, and the box of its visible cells (the modal box). Triangles reaching in front
of the near plane are dropped (such objects are not detected anyway).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

RASTER_WIDTH = 160       # cells across the image (1/8 of ScanNet's 1296 px)
CANVAS_MARGIN = 0.5      # canvas extension beyond each image border, fraction of the image
NEAR = 0.05              # metres


@dataclass(frozen=True)
class Visibility:
    """Per-object visibility in one frame (arrays of length N objects).

    Attributes:
        area: projected area in raster cells (inside the canvas).
        in_image: fraction of ``area`` inside the image (1 - truncation).
        visible: fraction of ``area`` inside the image and in front of every other object.
        modal: (N, 4) box of the visible cells in pixels, grown by one cell; NaN when none.
    """

    area: np.ndarray
    in_image: np.ndarray
    visible: np.ndarray
    modal: np.ndarray

    @property
    def occlusion(self) -> np.ndarray:
        """(N,) fraction of the in-image area hidden by other objects."""
        with np.errstate(divide="ignore", invalid="ignore"):
            occ = 1.0 - self.visible / self.in_image
        return np.where(self.in_image > 0, occ, 1.0)

    @property
    def truncation(self) -> np.ndarray:
        """(N,) fraction of the projected area outside the image."""
        return np.where(self.area > 0, 1.0 - self.in_image, 1.0)


@dataclass(frozen=True)
class Canvas:
    """The raster grid: ``cell`` pixels per cell, ``nx`` x ``ny`` cells, the image's top-left
    corner at canvas cell coordinates ``(ox, oy)``."""

    cell: float
    nx: int
    ny: int
    ox: float
    oy: float
    width: int
    height: int

    @staticmethod
    def for_image(width: int, height: int) -> Canvas:
        """The canvas of an image size."""
        cell = width / RASTER_WIDTH
        ox, oy = CANVAS_MARGIN * width / cell, CANVAS_MARGIN * height / cell
        nx, ny = int(np.ceil(width / cell + 2 * ox)), int(np.ceil(height / cell + 2 * oy))
        return Canvas(cell, nx, ny, ox, oy, width, height)

    def box_share(self, boxes: np.ndarray) -> np.ndarray:
        """(N,) fraction of each (N, 4) pixel box inside the canvas (0 for NaN boxes)."""
        lo = np.array([-self.ox, -self.oy]) * self.cell
        hi = np.array([self.nx - self.ox, self.ny - self.oy]) * self.cell
        size = boxes[:, 2:] - boxes[:, :2]
        inner = np.clip(np.minimum(boxes[:, 2:], hi) - np.maximum(boxes[:, :2], lo), 0, None)
        with np.errstate(divide="ignore", invalid="ignore"):
            share = np.prod(inner, axis=1) / np.prod(size, axis=1)
        return np.where(np.isfinite(share), np.clip(share, 0.0, 1.0), 0.0)

    def in_image(self) -> np.ndarray:
        """(ny * nx,) bool: cells whose centre lies inside the image."""
        x = (np.arange(self.nx) + 0.5 - self.ox) * self.cell
        y = (np.arange(self.ny) + 0.5 - self.oy) * self.cell
        ok = (y[:, None] >= 0) & (y[:, None] <= self.height) & (x[None] >= 0) & \
            (x[None] <= self.width)
        return ok.reshape(-1)


def camera_triangles(verts: np.ndarray, faces: np.ndarray, K: np.ndarray, T_cw: np.ndarray,
                     canvas: Canvas, cull: bool) -> tuple[np.ndarray, np.ndarray]:
    """(F', 3, 2) canvas coordinates and (F', 3) depths of the triangles in front of the
    near plane (front-facing only when ``cull``), from world (V, 3) verts and (F, 3) faces."""
    cam = verts @ T_cw[:3, :3].T + T_cw[:3, 3]
    tri = cam[faces]
    keep = np.all(tri[:, :, 2] > NEAR, axis=1)
    if cull:
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        keep &= np.einsum("ij,ij->i", n, tri[:, 0]) < 0
    tri = tri[keep]
    uv = tri @ K.T
    xy = uv[:, :, :2] / uv[:, :, 2:3] / canvas.cell + [canvas.ox, canvas.oy]
    return xy, tri[:, :, 2]


def rasterize(xy: np.ndarray, z: np.ndarray, nx: int,
              ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells covered by triangles: (P,) flat cell index, (P,) depth, (P,) triangle index.

    ``xy`` (F, 3, 2) canvas coordinates, ``z`` (F, 3) depths; a cell is covered when its
    centre is inside the triangle; depth is interpolated perspective-correctly (inverse depth
    is affine in the image). Triangles are processed in buckets of equal power-of-two
    bounding-box size.
    """
    lo = np.clip(np.ceil(xy.min(1) - 0.5), 0, [nx, ny]).astype(np.int64)
    hi = np.clip(np.floor(xy.max(1) - 0.5), -1, [nx - 1, ny - 1]).astype(np.int64)
    planes, flat = _planes(xy, z)
    idx = np.flatnonzero(np.all(hi >= lo, axis=1) & ~flat)
    if idx.size == 0:
        empty = np.zeros(0, np.int64)
        return empty, np.zeros(0), empty
    bucket = 2 ** np.ceil(np.log2(hi[idx] - lo[idx] + 1)).astype(np.int64)
    keys = bucket[:, 0] * 65536 + bucket[:, 1]
    out = [_raster_bucket(planes, lo, hi, idx[keys == k], int(k // 65536), int(k % 65536), nx)
           for k in np.unique(keys)]
    return tuple(np.concatenate(parts) for parts in zip(*out))


def _planes(xy: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) affine functions ``a x + b y + c`` of the barycentrics l0, l1 and of the
    inverse depth over each triangle, and (F,) which triangles are degenerate."""
    (x0, y0), (x1, y1), (x2, y2) = xy[:, 0].T, xy[:, 1].T, xy[:, 2].T
    den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
    flat = np.abs(den) < 1e-12
    den = np.where(flat, 1.0, den)
    a0, b0 = (y1 - y2) / den, (x2 - x1) / den
    a1, b1 = (y2 - y0) / den, (x0 - x2) / den
    l0 = np.stack([a0, b0, -(a0 * x2 + b0 * y2)], 1)
    l1 = np.stack([a1, b1, -(a1 * x2 + b1 * y2)], 1)
    w0, w1, w2 = (1.0 / z).T
    inv = l0 * (w0 - w2)[:, None] + l1 * (w1 - w2)[:, None]
    inv[:, 2] += w2
    return np.stack([l0, l1, inv], 1), flat


def _raster_bucket(planes, lo, hi, tris, bx: int, by: int, nx: int):
    gx, gy = _offsets(bx, by)
    cx = lo[tris, 0, None] + gx
    cy = lo[tris, 1, None] + gy
    px, py = cx + 0.5, cy + 0.5
    P = planes[tris]
    l0 = P[:, 0, 0, None] * px + P[:, 0, 1, None] * py + P[:, 0, 2, None]
    l1 = P[:, 1, 0, None] * px + P[:, 1, 1, None] * py + P[:, 1, 2, None]
    inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l0 + l1 <= 1 + 1e-9)
    inside &= (cx <= hi[tris, 0, None]) & (cy <= hi[tris, 1, None])
    rows, cols = np.nonzero(inside)
    x, y = cx[rows, cols], cy[rows, cols]
    inv = P[rows, 2, 0] * (x + 0.5) + P[rows, 2, 1] * (y + 0.5) + P[rows, 2, 2]
    return y * nx + x, 1.0 / inv, tris[rows]


@functools.lru_cache(maxsize=128)
def _offsets(bx: int, by: int) -> tuple[np.ndarray, np.ndarray]:
    gx, gy = np.meshgrid(np.arange(bx), np.arange(by))
    return gx.reshape(1, -1), gy.reshape(1, -1)


def frame_visibility(meshes: list[tuple[np.ndarray, np.ndarray, bool]], K: np.ndarray,
                     T_cw: np.ndarray, width: int, height: int,
                     boxes: np.ndarray | None = None) -> Visibility:
    """Visibility of every object in one frame.

    Args:
        meshes: per object (world vertices (V, 3), faces (F, 3), closed-and-outward flag).
        K: (3, 3) intrinsics; T_cw: (4, 4) world -> camera; width, height: image size.
        boxes: (N, 4) amodal boxes in pixels (NaN rows: undefined, the object counts as
            invisible); the part of an object beyond the canvas is estimated as the part of
            its box beyond it, so near objects that overflow the canvas are not overrated.
    """
    canvas = Canvas.for_image(width, height)
    xys, zs, owner = [], [], []
    for i, (verts, faces, closed) in enumerate(meshes):
        xy, z = camera_triangles(verts, faces, K, T_cw, canvas, closed)
        xys.append(xy)
        zs.append(z)
        owner.append(np.full(len(z), i))
    n = len(meshes)
    if n == 0:
        return Visibility(np.zeros(0), np.zeros(0), np.zeros(0), np.zeros((0, 4)))
    cells, depth, tri = rasterize(np.concatenate(xys), np.concatenate(zs), canvas.nx, canvas.ny)
    vis = _stats(canvas, n, cells, depth, np.concatenate(owner)[tri])
    if boxes is None:
        return vis
    share = canvas.box_share(np.asarray(boxes, dtype=float))
    return Visibility(vis.area, vis.in_image * share, vis.visible * share, vis.modal)


def _stats(canvas: Canvas, n: int, cells, depth, obj) -> Visibility:
    npix = canvas.nx * canvas.ny
    zbuf = np.full(npix, np.inf)
    np.minimum.at(zbuf, cells, depth)
    front = depth <= zbuf[cells] * (1 + 1e-9)
    cover = np.zeros((n, npix), bool)
    cover[obj, cells] = True
    seen = np.zeros((n, npix), bool)
    seen[obj[front], cells[front]] = True
    inside = canvas.in_image()
    seen &= inside
    area = cover.sum(1).astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        in_image = np.where(area > 0, (cover & inside).sum(1) / area, 0.0)
        visible = np.where(area > 0, seen.sum(1) / area, 0.0)
    return Visibility(area, in_image, visible, _modal_boxes(canvas, seen))


def _modal_boxes(canvas: Canvas, seen: np.ndarray) -> np.ndarray:
    """(N, 4) pixel boxes of the visible cells, one cell larger on every side; NaN if none."""
    grid = seen.reshape(len(seen), canvas.ny, canvas.nx)
    cols, rows = grid.any(1), grid.any(2)
    out = np.full((len(seen), 4), np.nan)
    for i in np.flatnonzero(cols.any(1)):
        c, r = np.flatnonzero(cols[i]), np.flatnonzero(rows[i])
        out[i] = [c[0] - 1, r[0] - 1, c[-1] + 2, r[-1] + 2]
    out[:, [0, 2]] = (out[:, [0, 2]] - canvas.ox) * canvas.cell
    out[:, [1, 3]] = (out[:, [1, 3]] - canvas.oy) * canvas.cell
    return out
