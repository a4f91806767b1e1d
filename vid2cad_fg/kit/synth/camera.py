"""ScanNet-like handheld cameras: intrinsics presets and smooth walking trajectories.

A person walks through the room visiting the objects one after the other (in order around
the room): at each visit they stand 1-2 m in front of the object, step sideways while
looking at it, then walk on and turn to the next one (the yaw sweeps). Eye height 1.2-1.7 m,
pitch 10-35 degrees down, a little roll, smooth noise on everything. The dense trajectory
(30 fps) is much longer than the video; its T frames are sampled uniformly from it, as the
paper samples 40 frames from a ScanNet video. Cameras are OpenCV (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.errors import Vid2CadError
from .paths import FreeSpace
from .room import Room, SynthObject


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: (3, 3) ``K`` and the image size in pixels."""

    K: np.ndarray
    width: int
    height: int

    def resized(self, width: int, height: int) -> Intrinsics:
        """The same field of view at another image size."""
        S = np.diag([width / self.width, height / self.height, 1.0])
        return Intrinsics(S @ self.K, int(width), int(height))


INTRINSICS = {
    "scannet": Intrinsics(np.array([[1169.6, 0.0, 646.3], [0.0, 1167.1, 489.9], [0, 0, 1.0]]),
                          1296, 968),
    "vga": Intrinsics(np.array([[577.9, 0.0, 319.5], [0.0, 577.9, 239.5], [0, 0, 1.0]]),
                      640, 480),
}
"""Presets: ScanNet's colour camera (1296 x 968) and its 640 x 480 depth-sized twin."""

FPS = 30.0
EYE_HEIGHT = (1.2, 1.7)          # metres
PITCH_DEG = (10.0, 35.0)         # degrees down
VIEW_DISTANCE = (1.0, 2.2)       # metres beyond the object's half diagonal
CLEAR_OBJECTS = 0.3              # metres between a standing point and any footprint
CLEAR_WALLS = 0.3                # metres between a standing point and the walls
MIN_VISITS = 4
WALK_SPEED = 0.6                 # metres per second between visits
MAX_TURN_DEG = 90.0              # degrees per second: the fastest yaw sweep


def intrinsics(spec: str | Intrinsics, width: int | None = None,
               height: int | None = None) -> Intrinsics:
    """A preset by name (``scannet``, ``vga``) or an :class:`Intrinsics`, optionally resized."""
    if isinstance(spec, str):
        if spec not in INTRINSICS:
            raise Vid2CadError(f"unknown intrinsics {spec!r}; expected one of "
                               f"{', '.join(INTRINSICS)}")
        spec = INTRINSICS[spec]
    if width is not None or height is not None:
        w = width or round(spec.width * (height / spec.height))
        h = height or round(spec.height * (width / spec.width))
        spec = spec.resized(w, h)
    return spec


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) OpenCV camera-to-world pose at ``eye`` looking at ``target`` (+y down)."""
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    T[:3, 3] = eye
    return T


def camera_poses(eyes: np.ndarray, yaw: np.ndarray, pitch: np.ndarray,
                 roll: np.ndarray) -> np.ndarray:
    """(N, 4, 4) camera-to-world poses at (N, 3) ``eyes`` from (N,) heading ``yaw`` (about
    world +z), ``pitch`` (down) and ``roll`` (about the optical axis), radians."""
    cp, sp = np.cos(pitch), np.sin(pitch)
    f = np.stack([cp * np.cos(yaw), cp * np.sin(yaw), -sp], axis=1)
    r0 = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], axis=1)
    d0 = np.cross(f, r0)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    T = np.tile(np.eye(4), (len(eyes), 1, 1))
    T[:, :3, :3] = np.stack([c * r0 + s * d0, -s * r0 + c * d0, f], axis=2)
    T[:, :3, 3] = eyes
    return T


def smooth_noise(rng: np.random.Generator, n: int, sigma: float, corr: float,
                 dim: int = 1) -> np.ndarray:
    """(n, dim) Gaussian noise of std ``sigma`` correlated over ``corr`` samples."""
    corr = max(corr, 1e-3)
    half = int(np.ceil(3 * corr))
    white = rng.standard_normal((n + 2 * half, dim))
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / corr) ** 2)
    k /= np.sqrt((k ** 2).sum())
    out = np.stack([np.convolve(white[:, j], k, mode="valid") for j in range(dim)], axis=1)
    return sigma * out[:n]


def _gauss_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """(n, d) ``x`` smoothed along axis 0 by a Gaussian of ``sigma`` samples (edges held)."""
    half = int(np.ceil(3 * sigma))
    if half < 1:
        return x
    k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], half, 0), x, np.repeat(x[-1:], half, 0)])
    return np.stack([np.convolve(pad[:, j], k, mode="valid") for j in range(x.shape[1])], 1)


def visit_order(rng: np.random.Generator, room: Room, objects: list[SynthObject]) -> list[int]:
    """Object indices in the order visited: around the room from a random start, at least
    :data:`MIN_VISITS` visits (few objects are visited again from new angles)."""
    if not objects:
        return []
    rel = np.array([o.centre_world()[:2] for o in objects]) - room.centre
    order = list(np.argsort(np.arctan2(rel[:, 1], rel[:, 0])))
    start = int(rng.integers(len(order)))
    order = order[start:] + order[:start]
    if rng.random() < 0.5:
        order = order[::-1]
    n = max(MIN_VISITS, len(order))
    return [int(order[i % len(order)]) for i in range(n)]


class _Walker:
    """Chooses standing points: inside the walls, clear of furniture, facing the object.
    ``eye`` is the world z of the eyes."""

    def __init__(self, rng: np.random.Generator, room: Room, objects: list[SynthObject],
                 eye: float):
        self.rng, self.room, self.objects, self.eye = rng, room, objects, eye
        self.footprints = [o.footprint() for o in objects]
        self.boxes = _world_boxes(objects)
        self.space = FreeSpace(room, self.footprints, CLEAR_WALLS, CLEAR_OBJECTS)
        self._tight: FreeSpace | None = None

    def route(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(K, 2) waypoints from ``a`` to ``b``: around the furniture, squeezing through
        narrow gaps when needed, straight when even that fails."""
        path = self.space.route(a, b)
        if path is None:
            if self._tight is None:
                self._tight = FreeSpace(self.room, self.footprints, 0.2, 0.1)
            path = self._tight.route(a, b)
        return path if path is not None else np.array([a, b])

    def free(self, xy: np.ndarray) -> bool:
        """Whether a person can stand at (2,) ``xy``."""
        if not self.room.contains(xy, CLEAR_WALLS)[0]:
            return False
        return not any(fp.contains(xy, CLEAR_OBJECTS)[0] for fp in self.footprints)

    def viewpoint(self, i: int, prev: np.ndarray | None, phi0: float | None) -> tuple:
        """(standing point (2,), azimuth) for a visit of object ``i``; the best of a few
        candidates (free, unoccluded, near the previous standing point)."""
        obj = self.objects[i]
        centre = obj.centre_world()
        reach = float(np.linalg.norm(obj.half_extent()[[0, 2]]))
        best, best_score = None, -np.inf
        for _ in range(24):
            phi = self._azimuth(obj, centre, prev, phi0)
            d = reach + self.rng.uniform(*VIEW_DISTANCE)
            xy = centre[:2] + d * np.array([np.cos(phi), np.sin(phi)])
            score = self._score(xy, centre, i, prev)
            if score > best_score:
                best, best_score = (xy, phi), score
        if not self.free(best[0]):              # nothing free: the nearest free floor cell
            best = (self.space.nearest_free(best[0]), best[1])
        return best

    def _azimuth(self, obj: SynthObject, centre: np.ndarray, prev, phi0) -> float:
        front = np.arctan2(*obj.front()[::-1])
        if phi0 is not None:              # another visit of the same object: walk round it
            phi = phi0 + np.deg2rad(self.rng.uniform(30, 60)) * self.rng.choice([-1, 1])
        elif prev is not None and not obj.wall:
            rel = prev - centre[:2]
            phi = np.arctan2(rel[1], rel[0]) + self.rng.normal(0, np.deg2rad(35))
        else:
            phi = front + self.rng.uniform(-np.pi, np.pi) * (0.35 if obj.wall else 1.0)
        if obj.wall:                      # wall objects are seen from the front half
            off = np.angle(np.exp(1j * (phi - front)))
            phi = front + np.clip(off, -np.deg2rad(65), np.deg2rad(65))
        return float(phi)

    def _score(self, xy: np.ndarray, centre: np.ndarray, i: int, prev) -> float:
        score = 0.0 if self.free(xy) else -100.0
        eye = np.array([xy[0], xy[1], self.eye])
        score -= 10.0 * _blocked(eye, centre, self.boxes, skip=i)
        if prev is not None:
            score -= 0.3 * float(np.linalg.norm(xy - prev))
        return score

    def push_out(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """(N, 2) points moved out of every footprint grown by ``margin``, to its nearest
        side that lies inside the room, and kept 0.2 m inside the walls."""
        lo, hi = self.room.origin[:2] + 0.2, self.room.origin[:2] + self.room.size[:2] - 0.2
        xy = np.clip(xy, lo, hi)
        for fp in self.footprints * 3:       # again: leaving one may enter its neighbour
            local = (xy - fp.centre) @ fp.axes.T
            lim = fp.half + margin
            inside = np.all(np.abs(local) < lim, axis=1)
            if inside.any():
                xy[inside] = _exit(fp, local[inside], lim, lo, hi)
        return xy


def _exit(fp, local: np.ndarray, lim: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(n, 2) world points: (n, 2) footprint-local points moved to the nearest side of the
    rectangle ``|local| <= lim`` whose exit point is inside [lo, hi]."""
    cand = np.repeat(local[:, None, :], 4, axis=1)
    cand[:, 0, 0], cand[:, 1, 0] = lim[0], -lim[0]
    cand[:, 2, 1], cand[:, 3, 1] = lim[1], -lim[1]
    world = fp.centre + cand @ fp.axes
    cost = np.linalg.norm(cand - local[:, None, :], axis=2)
    inside = np.all((world >= lo) & (world <= hi), axis=2)
    cost = np.where(inside, cost, cost + 1e3)
    return world[np.arange(len(local)), np.argmin(cost, axis=1)]


def _world_boxes(objects: list[SynthObject]) -> list[tuple]:
    """(R, t, s, lo, hi) per object for segment tests in the CAD frame."""
    return [(o.R, o.t, o.s, o.model.cad.box_min, o.model.cad.box_max) for o in objects]


def _blocked(eye: np.ndarray, target: np.ndarray, boxes: list[tuple], skip: int) -> int:
    """How many boxes (other than ``skip``) the segment eye -> target passes through."""
    hits = 0
    for j, (R, t, s, lo, hi) in enumerate(boxes):
        if j == skip:
            continue
        a = (R.T @ (eye - t)) / s
        b = (R.T @ (target - t)) / s
        d = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            t0, t1 = (lo - a) / d, (hi - a) / d
        tmin = np.nanmax(np.minimum(t0, t1))
        tmax = np.nanmin(np.maximum(t0, t1))
        hits += bool(tmin < tmax and tmax > 0.0 and tmin < 0.95)
    return hits


def control_points(rng: np.random.Generator, walker: _Walker) -> tuple[np.ndarray, ...]:
    """Key frames of the walk: (K, 2) standing points / route waypoints at (K,) times, and
    (L, 3) gaze targets at (L,) times (seconds)."""
    objects = walker.objects
    points, p_times, gazes, g_times = [], [], [], []
    prev, now, last_phi = None, 0.0, {}
    for i in visit_order(rng, walker.room, objects):
        vp, phi = walker.viewpoint(i, prev, last_phi.get(i))
        last_phi[i] = phi
        side = np.array([-np.sin(phi), np.cos(phi)]) * rng.uniform(0.15, 0.4) * rng.choice([-1, 1])
        a, b = vp - side, vp + side
        a, b = (a if walker.free(a) else vp), (b if walker.free(b) else vp)
        gaze = objects[i].centre_world() + rng.normal(0, 0.08, 3)
        if prev is not None:
            route = walker.route(prev, a)
            steps = np.linalg.norm(np.diff(route, axis=0), axis=1)
            span = max(1.2, float(steps.sum()) / WALK_SPEED)
            for w, frac in zip(route[1:-1], np.cumsum(steps)[:-1] / max(steps.sum(), 1e-9)):
                points.append(w)
                p_times.append(now + frac * span)
            now += span
        dwell = rng.uniform(2.5, 4.5)
        points += [a, b]
        p_times += [now, now + dwell]
        gazes += [gaze, gaze]
        g_times += [now, now + dwell]
        now, prev = now + dwell, b
    return np.array(points), np.array(p_times), np.array(gazes), np.array(g_times)


@dataclass(frozen=True)
class Trajectory:
    """A dense camera path: (M, 4, 4) camera-to-world ``poses`` every ``dt`` seconds."""

    poses: np.ndarray
    dt: float


def handheld_trajectory(rng: np.random.Generator, room: Room, objects: list[SynthObject],
                        min_frames: int = 1) -> Trajectory:
    """A walk through the room: at :data:`FPS`, or faster when needed for ``min_frames``."""
    eye = rng.uniform(*EYE_HEIGHT)
    walker = _Walker(rng, room, objects, room.floor + eye)
    if objects:
        P, TP, G, TG = control_points(rng, walker)
    else:                                  # an empty room: look around from the middle
        c = room.centre
        P, TP = np.array([c, c + 0.5]), np.array([0.0, 8.0])
        G, TG = np.array([[c[0] + 2, c[1], room.floor + 0.5],
                          [c[0], c[1] + 2, room.floor + 0.5]]), TP
    dt = min(1.0 / FPS, TP[-1] / (2 * max(min_frames, 1)))
    rate = 1.0 / dt
    t = np.arange(0.0, TP[-1] + dt / 2, dt)
    xy = np.stack([np.interp(t, TP, P[:, k]) for k in range(2)], axis=1)
    gaze = np.stack([np.interp(t, TG, G[:, k]) for k in range(3)], axis=1)
    xy = _gauss_smooth(xy, 0.4 * rate) + smooth_noise(rng, len(t), 0.03, rate, 2)
    gaze = _gauss_smooth(gaze, 0.4 * rate)
    xy = walker.push_out(_gauss_smooth(walker.push_out(xy, 0.1), 0.25 * rate), 0.05)
    z = room.floor + np.clip(eye + smooth_noise(rng, len(t), 0.04, 2 * rate)[:, 0], *EYE_HEIGHT)
    return Trajectory(_orient(rng, np.column_stack([xy, z]), gaze, rate), dt)


def _orient(rng: np.random.Generator, eyes: np.ndarray, gaze: np.ndarray,
            rate: float) -> np.ndarray:
    """(M, 4, 4) poses looking from (M, 3) ``eyes`` towards (M, 3) ``gaze`` with noise."""
    n = len(eyes)
    g = gaze - eyes
    heading = _gauss_smooth(g[:, :2], 0.5 * rate)     # far targets steer more than near ones
    yaw = _rate_limited(np.unwrap(np.arctan2(heading[:, 1], heading[:, 0])),
                        np.deg2rad(MAX_TURN_DEG) / rate)
    yaw = yaw + smooth_noise(rng, n, np.deg2rad(5), 1.5 * rate)[:, 0]
    pitch = np.arctan2(-g[:, 2], np.linalg.norm(g[:, :2], axis=1))
    pitch = pitch + smooth_noise(rng, n, np.deg2rad(3), 2 * rate)[:, 0]
    pitch = np.clip(pitch, *np.deg2rad(PITCH_DEG))
    roll = smooth_noise(rng, n, np.deg2rad(2), 2 * rate)[:, 0] + \
        smooth_noise(rng, n, np.deg2rad(0.3), 0.1 * rate)[:, 0]
    return camera_poses(eyes, yaw, pitch, roll)


def _rate_limited(x: np.ndarray, step: float) -> np.ndarray:
    """(n,) ``x`` followed with at most ``step`` change per sample."""
    out = np.empty_like(x)
    out[0] = x[0]
    for k in range(1, len(x)):
        out[k] = out[k - 1] + np.clip(x[k] - out[k - 1], -step, step)
    return out


def sample_frames(n_dense: int, n_frames: int) -> np.ndarray:
    """(n_frames,) distinct indices spread uniformly over ``n_dense`` dense frames."""
    return np.unique(np.round(np.linspace(0, n_dense - 1, n_frames)).astype(int))
