"""Mesh primitives and the procedural furniture builders of the synthetic CAD library.

Every builder returns a :class:`trimesh.Trimesh` in metres in a y-up frame whose front faces
-z (the ShapeNetCore v2 ``model_normalized`` convention: the backs of chairs, sofas and beds
in the real models of ``../shared/data/cads`` sit at +z). Parts are closed, outward-facing
primitives concatenated without boolean operations, so back faces can be culled when the
meshes are rendered. Models with a rotational symmetry are built exactly symmetric about the
vertical axis through their box centre.
"""

from __future__ import annotations

import numpy as np
import trimesh

SECTIONS = 24   # polygon sides of round parts: divisible by 4, so rot2 / rot4 are exact


def box(extents, centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    """Axis-aligned box of (3,) ``extents`` centred at (3,) ``centre``."""
    mesh = trimesh.creation.box(extents=np.asarray(extents, dtype=float))
    mesh.apply_translation(np.asarray(centre, dtype=float))
    return mesh


def frustum(r_bottom: float, r_top: float, y0: float, y1: float, centre_xz=(0.0, 0.0),
            scale_xz=(1.0, 1.0), sections: int = SECTIONS) -> trimesh.Trimesh:
    """Closed truncated cone along +y from ``y0`` to ``y1`` (radii may differ; ellipse via
    ``scale_xz``). Outward-facing triangles."""
    a = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], axis=1)
    bottom = ring * [r_bottom, 0, r_bottom] + [0, y0, 0]
    top = ring * [r_top, 0, r_top] + [0, y1, 0]
    verts = np.vstack([bottom, top, [[0, y0, 0], [0, y1, 0]]])
    i = np.arange(sections)
    j = (i + 1) % sections
    cb, ct = 2 * sections, 2 * sections + 1
    k = sections
    faces = np.vstack([np.stack([i, k + i, j], 1), np.stack([j, k + i, k + j], 1),
                       np.stack([np.full_like(i, cb), i, j], 1),
                       np.stack([np.full_like(i, ct), k + j, k + i], 1)])
    verts = verts * [scale_xz[0], 1.0, scale_xz[1]] + [centre_xz[0], 0.0, centre_xz[1]]
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def cylinder(radius: float, y0: float, y1: float, centre_xz=(0.0, 0.0),
             scale_xz=(1.0, 1.0)) -> trimesh.Trimesh:
    """Closed vertical cylinder from ``y0`` to ``y1``."""
    return frustum(radius, radius, y0, y1, centre_xz, scale_xz)


def blob(radii, centre) -> trimesh.Trimesh:
    """Ellipsoid (a UV sphere about +y, 15-degree segments, so rot2 / rot4 stay exact)
    scaled by (3,) ``radii`` and centred at (3,) ``centre``."""
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[8, 12])
    z_to_y = np.eye(4)
    z_to_y[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    mesh.apply_transform(z_to_y)
    mesh.vertices = mesh.vertices * np.asarray(radii, dtype=float) + np.asarray(centre, float)
    return mesh


def join(*parts: trimesh.Trimesh) -> trimesh.Trimesh:
    """Concatenate parts into one mesh (no boolean union)."""
    return trimesh.util.concatenate(list(parts))


def legs(xs, zs, width: float, y0: float, y1: float) -> list[trimesh.Trimesh]:
    """Square legs of side ``width`` at every (x, z) of ``xs`` x ``zs``, from y0 to y1."""
    return [box([width, y1 - y0, width], [x, (y0 + y1) / 2, z]) for x in xs for z in zs]


def panel_box(w: float, h: float, d: float, t: float, y0: float = 0.0,
              back: bool = True) -> list[trimesh.Trimesh]:
    """Open-front carcass of outer size w x h x d from ``y0``: sides, top, bottom, back."""
    parts = [box([t, h, d], [sx * (w - t) / 2, y0 + h / 2, 0]) for sx in (-1, 1)]
    parts += [box([w - 2 * t, t, d], [0, y0 + y, 0]) for y in (t / 2, h - t / 2)]
    if back:
        parts.append(box([w - 2 * t, h - 2 * t, t], [0, y0 + h / 2, (d - t) / 2]))
    return parts


# ---------------------------------------------------------------------------------- chairs


def chair_plain(w=0.46, h=0.86, d=0.50) -> trimesh.Trimesh:
    seat = box([w, 0.05, d], [0, 0.45, 0])
    back = box([w, h - 0.475, 0.04], [0, (0.475 + h) / 2, d / 2 - 0.02])
    return join(seat, back, *legs([-(w / 2 - 0.03), w / 2 - 0.03],
                                  [-(d / 2 - 0.03), d / 2 - 0.03], 0.04, 0.0, 0.425))


def chair_arms(w=0.62, h=0.90, d=0.60) -> trimesh.Trimesh:
    base = chair_plain(w, h, d)
    arms = [box([0.06, 0.04, d - 0.06], [sx * (w / 2 - 0.03), 0.66, -0.03]) for sx in (-1, 1)]
    posts = [box([0.04, 0.19, 0.04], [sx * (w / 2 - 0.03), 0.565, -(d / 2 - 0.06)])
             for sx in (-1, 1)]
    return join(base, *arms, *posts)


def chair_office(w=0.64, h=1.02, d=0.64) -> trimesh.Trimesh:
    spokes = []
    for k in range(5):
        a = 2 * np.pi * k / 5 + np.pi / 2
        spoke = box([w / 2, 0.04, 0.05], [w / 4, 0.04, 0])
        T = trimesh.transformations.rotation_matrix(a, [0, 1, 0])
        spokes.append(spoke.apply_transform(T))
    column = cylinder(0.03, 0.06, 0.44)
    seat = box([0.5, 0.08, 0.5], [0, 0.48, 0])
    back = box([0.46, h - 0.6, 0.06], [0, (0.6 + h) / 2, 0.24])
    strut = box([0.06, 0.1, 0.06], [0, 0.55, 0.24])
    return join(*spokes, column, seat, back, strut)


def chair_stool(r=0.19, h=0.66) -> trimesh.Trimesh:
    base = cylinder(0.9 * r, 0.0, 0.03)
    column = cylinder(0.03, 0.03, h - 0.06)
    foot = frustum(0.7 * r, 0.7 * r, 0.25, 0.27)
    seat = cylinder(r, h - 0.06, h)
    return join(base, column, foot, seat)


# ---------------------------------------------------------------------------------- tables


def table_round(r=0.50, h=0.74) -> trimesh.Trimesh:
    return join(cylinder(r, h - 0.04, h), cylinder(0.05, 0.03, h - 0.04),
                cylinder(0.55 * r, 0.0, 0.03))


def table_square(w=0.90, h=0.74) -> trimesh.Trimesh:
    p = w / 2 - 0.05
    return join(box([w, 0.04, w], [0, h - 0.02, 0]), *legs([-p, p], [-p, p], 0.05, 0, h - 0.04))


def table_rect(w=1.60, h=0.75, d=0.85) -> trimesh.Trimesh:
    px, pz = w / 2 - 0.06, d / 2 - 0.06
    apron = [box([w - 0.2, 0.08, 0.03], [0, h - 0.08, sz * pz]) for sz in (-1, 1)]
    return join(box([w, 0.04, d], [0, h - 0.02, 0]), *apron,
                *legs([-px, px], [-pz, pz], 0.05, 0, h - 0.04))


def table_coffee(w=1.10, h=0.42, d=0.60) -> trimesh.Trimesh:
    px, pz = w / 2 - 0.05, d / 2 - 0.05
    return join(box([w, 0.04, d], [0, h - 0.02, 0]), box([w - 0.1, 0.02, d - 0.1], [0, 0.12, 0]),
                *legs([-px, px], [-pz, pz], 0.04, 0, h - 0.04))


def table_desk(w=1.40, h=0.75, d=0.70) -> trimesh.Trimesh:
    pedestal = box([0.42, h - 0.04, d - 0.04], [w / 2 - 0.23, (h - 0.04) / 2, 0])
    drawers = [box([0.38, 0.2, 0.02], [w / 2 - 0.23, y, -d / 2 + 0.005]) for y in (0.15, 0.4, 0.62)]
    modesty = box([w - 0.5, 0.4, 0.02], [-0.2, h - 0.3, d / 2 - 0.03])
    side = box([0.04, h - 0.04, d - 0.04], [-w / 2 + 0.02, (h - 0.04) / 2, 0])
    return join(box([w, 0.04, d], [0, h - 0.02, 0]), pedestal, *drawers, modesty, side)


# ----------------------------------------------------------------------------------- sofas


def sofa_straight(w=2.10, h=0.86, d=0.92) -> trimesh.Trimesh:
    base = box([w, 0.42, d], [0, 0.21, 0])
    back = box([w, h - 0.42, 0.22], [0, (0.42 + h) / 2, d / 2 - 0.11])
    arms = [box([0.2, 0.22, d - 0.22], [sx * (w / 2 - 0.1), 0.53, -0.11]) for sx in (-1, 1)]
    cushions = [box([(w - 0.44) / 2 - 0.02, 0.1, d - 0.26], [sx * (w - 0.44) / 4, 0.47, -0.12])
                for sx in (-1, 1)]
    return join(base, back, *arms, *cushions)


def sofa_loveseat() -> trimesh.Trimesh:
    return sofa_straight(w=1.50, h=0.84, d=0.88)


def sofa_l(w=2.50, h=0.86, d=0.92, chaise=1.65) -> trimesh.Trimesh:
    main = sofa_straight(w, h, d)
    ext_d = chaise - d
    ext = box([0.9, 0.42, ext_d], [w / 2 - 0.45, 0.21, -d / 2 - ext_d / 2])
    cushion = box([0.86, 0.1, ext_d], [w / 2 - 0.45, 0.47, -d / 2 - ext_d / 2])
    return join(main, ext, cushion)


# -------------------------------------------------------------------------------- cabinets


def cabinet_doors(w=0.80, h=0.90, d=0.45) -> trimesh.Trimesh:
    body = box([w, h - 0.08, d], [0, 0.04 + (h - 0.08) / 2, 0])
    plinth = box([w - 0.04, 0.08, d - 0.04], [0, 0.04, 0])
    handles = [box([0.02, 0.14, 0.025], [sx * 0.05, h * 0.7, -d / 2 - 0.0125]) for sx in (-1, 1)]
    top = box([w + 0.02, 0.03, d + 0.02], [0, h + 0.015, 0])
    return join(body, plinth, *handles, top)


def cabinet_drawers(w=0.90, h=1.00, d=0.50) -> trimesh.Trimesh:
    body = box([w, h - 0.06, d], [0, 0.06 + (h - 0.06) / 2, 0])
    feet = legs([-(w / 2 - 0.04), w / 2 - 0.04], [-(d / 2 - 0.04), d / 2 - 0.04], 0.04, 0, 0.06)
    step = (h - 0.1) / 4
    fronts = [box([w - 0.06, step - 0.03, 0.02], [0, 0.1 + step * (k + 0.5), -d / 2 - 0.01])
              for k in range(4)]
    knobs = [box([0.1, 0.02, 0.02], [0, 0.1 + step * (k + 0.5), -d / 2 - 0.03]) for k in range(4)]
    return join(body, *feet, *fronts, *knobs)


def cabinet_wardrobe(w=1.00, h=1.95, d=0.60) -> trimesh.Trimesh:
    body = box([w, h - 0.05, d], [0, 0.05 + (h - 0.05) / 2, 0])
    plinth = box([w - 0.04, 0.05, d - 0.04], [0, 0.025, 0])
    handles = [box([0.02, 0.3, 0.025], [sx * 0.04, 1.05, -d / 2 - 0.0125]) for sx in (-1, 1)]
    return join(body, plinth, *handles)


def cabinet_sideboard(w=1.60, h=0.78, d=0.45) -> trimesh.Trimesh:
    body = box([w, h - 0.18, d], [0, 0.18 + (h - 0.18) / 2, 0])
    feet = legs([-(w / 2 - 0.06), w / 2 - 0.06], [-(d / 2 - 0.05), d / 2 - 0.05], 0.04, 0, 0.18)
    handles = [box([0.12, 0.02, 0.02], [x, h - 0.12, -d / 2 - 0.01]) for x in (-0.4, 0.0, 0.4)]
    return join(body, *feet, *handles)


# ------------------------------------------------------------------------------ bookshelves


def bookshelf_tall(w=0.80, h=1.80, d=0.30, shelves=5) -> trimesh.Trimesh:
    t = 0.02
    parts = panel_box(w, h, d, t)
    for k in range(1, shelves):
        parts.append(box([w - 2 * t, t, d - t], [0, h * k / shelves, -t / 2]))
    return join(*parts)


def bookshelf_wide(w=1.40, h=1.10, d=0.35) -> trimesh.Trimesh:
    t = 0.025
    parts = panel_box(w, h, d, t) + [box([t, h - 2 * t, d - t], [0.1, h / 2, -t / 2])]
    parts += [box([w - 2 * t, t, d - t], [0, y, -t / 2]) for y in (h / 3, 2 * h / 3)]
    return join(*parts)


def bookshelf_narrow() -> trimesh.Trimesh:
    return bookshelf_tall(w=0.50, h=1.95, d=0.30, shelves=6)


def bookshelf_ladder(w=0.65, h=1.75, d=0.42) -> trimesh.Trimesh:
    rails = [box([0.04, h, 0.04], [sx * (w / 2 - 0.02), h / 2, d / 2 - 0.02]) for sx in (-1, 1)]
    rails += [box([0.04, h, 0.04], [sx * (w / 2 - 0.02), h / 2, -d / 2 + 0.02]) for sx in (-1, 1)]
    shelves = [box([w, 0.025, d * (1 - 0.6 * k / 4)], [0, 0.1 + k * (h - 0.2) / 4,
                                                        d / 2 - d * (1 - 0.6 * k / 4) / 2])
               for k in range(5)]
    return join(*rails, *shelves)


# -------------------------------------------------------------------------------- displays


def display_monitor(w=0.56, h=0.46, d=0.20) -> trimesh.Trimesh:
    panel = box([w, 0.34, 0.03], [0, h - 0.17, 0.0])
    neck = box([0.05, 0.16, 0.03], [0, 0.09, 0.03])
    foot = box([0.24, 0.015, d], [0, 0.0075, 0.0])
    return join(panel, neck, foot)


def display_tv(w=1.10, h=0.70, d=0.26) -> trimesh.Trimesh:
    panel = box([w, 0.64, 0.05], [0, h - 0.32, 0])
    feet = [box([0.06, 0.06, d], [sx * (w / 2 - 0.15), 0.03, 0]) for sx in (-1, 1)]
    return join(panel, *feet)


def display_allinone(w=0.62, h=0.50, d=0.22) -> trimesh.Trimesh:
    panel = box([w, 0.40, 0.025], [0, h - 0.2, -0.02])
    chin = box([w, 0.06, 0.025], [0, h - 0.43, -0.02])
    stand = box([0.18, 0.26, 0.02], [0, 0.13, 0.06])
    foot = box([0.2, 0.01, d], [0, 0.005, 0])
    return join(panel, chin, stand, foot)


def display_crt(w=0.42, h=0.40, d=0.44) -> trimesh.Trimesh:
    front = box([w, h, 0.12], [0, h / 2, -d / 2 + 0.06])
    tube = box([w * 0.7, h * 0.75, d - 0.12], [0, h * 0.45, 0.06])
    return join(front, tube)


# ------------------------------------------------------------------------------- trashbins


def trashbin_round(r=0.15, h=0.42) -> trimesh.Trimesh:
    return join(frustum(0.85 * r, r, 0.0, h - 0.02), cylinder(1.04 * r, h - 0.02, h))


def trashbin_square(w=0.28, h=0.46) -> trimesh.Trimesh:
    return join(box([w, h - 0.03, w], [0, (h - 0.03) / 2, 0]),
                box([w + 0.02, 0.03, w + 0.02], [0, h - 0.015, 0]))


def trashbin_rect(w=0.36, h=0.60, d=0.26) -> trimesh.Trimesh:
    return join(box([w, h - 0.04, d], [0, (h - 0.04) / 2, 0]),
                box([w + 0.02, 0.04, d + 0.02], [0, h - 0.02, 0]))


def trashbin_pedal(w=0.30, h=0.52, d=0.28) -> trimesh.Trimesh:
    body = cylinder(w / 2, 0.02, h - 0.03, scale_xz=(1.0, d / w))
    lid = cylinder(w / 2 + 0.005, h - 0.03, h, scale_xz=(1.0, d / w))
    foot = box([0.9 * w, 0.02, d], [0, 0.01, 0])
    pedal = box([0.12, 0.03, 0.08], [0, 0.035, -d / 2 - 0.04])
    return join(body, lid, foot, pedal)


# -------------------------------------------------------------------------------- bathtubs


def _tub_walls(w, h, d, t, y0=0.0) -> list[trimesh.Trimesh]:
    return [box([w, t, d], [0, y0 + t / 2, 0])] + \
        [box([t, h - t, d], [sx * (w - t) / 2, y0 + t + (h - t) / 2, 0]) for sx in (-1, 1)] + \
        [box([w - 2 * t, h - t, t], [0, y0 + t + (h - t) / 2, sz * (d - t) / 2]) for sz in (-1, 1)]


def bathtub_alcove(w=1.60, h=0.56, d=0.76) -> trimesh.Trimesh:
    tap = cylinder(0.025, h, h + 0.12, centre_xz=(-w / 2 + 0.08, d / 2 - 0.1))
    spout = box([0.14, 0.03, 0.03], [-w / 2 + 0.13, h + 0.1, d / 2 - 0.1])
    return join(*_tub_walls(w, h, d, 0.08), tap, spout)


def bathtub_oval(w=1.65, h=0.60, d=0.80) -> trimesh.Trimesh:
    scale = (1.0, d / w)
    shell = [cylinder(w / 2, 0.0, 0.1, scale_xz=scale)]
    n = 12
    for k in range(n):   # a ring of wall segments, symmetric under 180 degrees about y
        a = 2 * np.pi * (k + 0.5) / n
        seg = box([0.07, h - 0.1, w * np.sin(np.pi / n) * 1.02], [w / 2 - 0.035, 0.05 + h / 2, 0])
        T = trimesh.transformations.rotation_matrix(a, [0, 1, 0])
        seg.apply_transform(T)
        seg.vertices[:, 2] *= scale[1]
        shell.append(seg)
    return join(*shell)


def bathtub_corner(w=1.50, h=0.58, d=1.00) -> trimesh.Trimesh:
    walls = _tub_walls(w, h, d, 0.1)
    deck = box([0.3, 0.06, d], [w / 2 - 0.15, h + 0.03, 0])
    apron = box([w, h, 0.04], [0, h / 2, -d / 2 - 0.02])
    return join(*walls, deck, apron)


# ------------------------------------------------------------------------------------ beds


def bed_single(w=0.95, h=0.95, d=2.05) -> trimesh.Trimesh:
    frame = box([w, 0.3, d], [0, 0.15, 0])
    mattress = box([w - 0.04, 0.2, d - 0.1], [0, 0.4, -0.03])
    head = box([w, h, 0.06], [0, h / 2, d / 2 - 0.03])
    pillow = box([0.6, 0.1, 0.35], [0, 0.55, d / 2 - 0.3])
    return join(frame, mattress, head, pillow)


def bed_double(w=1.65, h=1.10, d=2.15) -> trimesh.Trimesh:
    frame = box([w, 0.32, d - 0.1], [0, 0.16, 0])
    mattress = box([w - 0.06, 0.24, d - 0.2], [0, 0.44, 0])
    head = box([w, h, 0.08], [0, h / 2, d / 2 - 0.04])
    foot = box([w, 0.55, 0.06], [0, 0.275, -d / 2 + 0.03])
    pillows = [box([0.6, 0.12, 0.4], [sx * 0.38, 0.62, d / 2 - 0.35]) for sx in (-1, 1)]
    return join(frame, mattress, head, foot, *pillows)


def bed_platform(w=1.45, h=0.75, d=2.10) -> trimesh.Trimesh:
    platform = box([w + 0.2, 0.18, d], [0, 0.09, 0])
    mattress = box([w, 0.22, d - 0.2], [0, 0.29, -0.05])
    head = box([w + 0.2, h - 0.18, 0.1], [0, 0.18 + (h - 0.18) / 2, d / 2 - 0.05])
    duvet = box([w + 0.02, 0.06, d - 0.7], [0, 0.42, -0.3])
    return join(platform, mattress, head, duvet)


# ------------------------------------------------------------------------------ "other"


def lamp_floor(h=1.60, r=0.22) -> trimesh.Trimesh:
    return join(cylinder(0.16, 0.0, 0.03), cylinder(0.015, 0.03, h - 0.3),
                frustum(r, 0.6 * r, h - 0.32, h))


def lamp_square(h=1.50, w=0.36) -> trimesh.Trimesh:
    return join(box([0.26, 0.03, 0.26], [0, 0.015, 0]), box([0.03, h - 0.33, 0.03],
                                                             [0, 0.03 + (h - 0.33) / 2, 0]),
                box([w, 0.3, w], [0, h - 0.15, 0]))


def lamp_arc(h=1.85, reach=1.1) -> trimesh.Trimesh:
    base = box([0.34, 0.06, 0.34], [0, 0.03, 0])
    parts = [base]
    prev = np.array([0.0, 0.06])
    for k in range(1, 7):       # a polyline arc from the base up and over to the shade
        a = np.pi / 2 * k / 6
        p = np.array([reach * (1 - np.cos(a)), 0.06 + (h - 0.3) * np.sin(a)])
        mid, seg = (prev + p) / 2, p - prev
        piece = box([np.linalg.norm(seg) + 0.02, 0.025, 0.025], [0, 0, 0])
        piece.apply_transform(trimesh.transformations.rotation_matrix(
            np.arctan2(seg[1], seg[0]), [0, 0, 1]))
        piece.apply_translation([mid[0], mid[1], 0])
        parts.append(piece)
        prev = p
    shade = frustum(0.1, 0.22, h - 0.5, h - 0.25, centre_xz=(reach, 0.0))
    return join(*parts, shade)


def plant_pot(r=0.2, h=0.85) -> trimesh.Trimesh:
    pot = frustum(0.75 * r, r, 0.0, 0.32 * h)
    foliage = blob([1.3 * r, 0.38 * h, 1.3 * r], [0, 0.6 * h, 0])
    return join(pot, foliage)


def plant_tall(r=0.18, h=1.55) -> trimesh.Trimesh:
    pot = frustum(0.8 * r, r, 0.0, 0.3)
    stem = cylinder(0.02, 0.3, h - 0.3)
    leaves = [blob([0.9 * r * (1.3 - 0.2 * k), 0.15, 0.9 * r * (1.3 - 0.2 * k)],
                   [0, 0.55 + k * (h - 0.75) / 2, 0]) for k in range(3)]
    return join(pot, stem, *leaves)


def plant_square(w=0.40, h=0.95) -> trimesh.Trimesh:
    planter = box([w, 0.4, w], [0, 0.2, 0])
    foliage = blob([0.6 * w, 0.3, 0.6 * w], [0, 0.4 + 0.27, 0])
    return join(planter, foliage)


def nightstand_drawers(w=0.50, h=0.58, d=0.40) -> trimesh.Trimesh:
    body = box([w, h - 0.04, d], [0, 0.04 + (h - 0.04) / 2, 0])
    feet = legs([-(w / 2 - 0.03), w / 2 - 0.03], [-(d / 2 - 0.03), d / 2 - 0.03], 0.03, 0, 0.04)
    fronts = [box([w - 0.04, 0.22, 0.02], [0, y, -d / 2 - 0.01]) for y in (0.18, 0.42)]
    knobs = [box([0.04, 0.03, 0.03], [0, y, -d / 2 - 0.035]) for y in (0.18, 0.42)]
    return join(body, *feet, *fronts, *knobs)


def nightstand_open(w=0.45, h=0.55, d=0.38) -> trimesh.Trimesh:
    carcass = panel_box(w, h - 0.1, d, 0.02, y0=0.1)
    drawer = box([w - 0.04, 0.14, 0.02], [0, h - 0.1, -d / 2 - 0.01])
    return join(*carcass, drawer, *legs([-(w / 2 - 0.03), w / 2 - 0.03],
                                        [-(d / 2 - 0.03), d / 2 - 0.03], 0.03, 0.0, 0.1))


def nightstand_legs(w=0.52, h=0.62, d=0.42) -> trimesh.Trimesh:
    top = box([w, 0.03, d], [0, h - 0.015, 0])
    drawer = box([w - 0.04, 0.16, d - 0.04], [0, h - 0.11, 0])
    shelf = box([w - 0.04, 0.02, d - 0.04], [0, 0.16, 0])
    return join(top, drawer, shelf, *legs([-(w / 2 - 0.025), w / 2 - 0.025],
                                          [-(d / 2 - 0.025), d / 2 - 0.025], 0.03, 0, h - 0.03))
