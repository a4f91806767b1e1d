"""Per-frame network errors: noise profiles and the detector model that applies them.

A profile imitates a single-image CAD detector (Mask2CAD / ROCA on ScanNet): box and centre
jitter that grows when the object is truncated or occluded; rotation noise with a per-object
bias, plus 90 / 180 degree flips about the CAD up axis that persist over runs of frames (a
Markov chain per object); scale noise with a per-object bias; confusion with a plausible other
class; misses (more likely when occluded, truncated or small) and objects that are rarely
detected at all; false positives (random or ghost boxes, random class, no ``track_id``);
shape codes near the true model's (sometimes nearer another model), and the retrieved
``cad_id`` that follows from them. Scores are lower for occluded, truncated and false boxes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from ...core.errors import Vid2CadError
from ...core.geometry import rot_y


@dataclass(frozen=True)
class NoiseProfile:
    """Detector error model; every field defaults to "no error".

    Attributes:
        box_px, centre_px: Gaussian jitter of box sides and centres, pixels.
        rot_deg: rotation noise (isotropic axis-angle std), degrees.
        scale_rel: multiplicative per-axis scale noise (std of the log).
        flip_rate: stationary fraction of frames whose rotation is flipped about the CAD up.
        box_outlier_rate: fraction of frames whose box is displaced by 40-80 px (at 640 px
            width; proportionally more at higher resolution).
        scale_outlier_rate: fraction of frames whose scale is off by a factor 1.5-2.
        box_rel, centre_rel: extra jitter std as a fraction of the box width / height.
        yaw_deg: extra rotation noise about the CAD up axis (std, degrees).
        rot_bias_deg: std of a per-object constant yaw error, degrees.
        difficulty_gain: every jitter std is multiplied by
            ``1 + gain * (occlusion + truncation)``.
        flip_persistence: 0 = flips independent per frame; towards 1 = long runs (a Markov
            chain with mean flipped run ``1 / ((1 - flip_rate)(1 - persistence))`` frames).
        flip90_share: share of flips by +-90 degrees (the rest are 180 degrees).
        scale_bias_rel: std of the log of a per-object constant scale error.
        confusion_rate: probability per detection of reporting a plausible other class.
        miss_rate: base probability of missing a visible object in a frame.
        miss_occlusion, miss_truncation, miss_small: added miss probability per unit of
            occlusion, truncation and smallness (1 for a box of 1 % of the image width).
        rare_rate: fraction of objects the detector rarely fires on.
        rare_keep: detection probability factor of those.
        fp_rate: false positives per frame (Poisson mean).
        code_sigma: std per dimension of the predicted shape code.
        score_sigma: std of the score noise.
        min_visible: smallest visible fraction of an object that can be detected.
        min_box: smallest side of the visible box that can be detected, fraction of the
            image width.
        jitter_corr: correlation of the Gaussian jitter (box, centre, rotation, yaw, scale)
            between successive detections of one object (an AR(1) process per object and
            channel; 0 = independent per frame). Neighbouring video frames look alike, so a
            network's errors on them are alike too.
    """

    box_px: float = 0.0
    centre_px: float = 0.0
    rot_deg: float = 0.0
    scale_rel: float = 0.0
    flip_rate: float = 0.0
    box_outlier_rate: float = 0.0
    scale_outlier_rate: float = 0.0
    box_rel: float = 0.0
    centre_rel: float = 0.0
    yaw_deg: float = 0.0
    rot_bias_deg: float = 0.0
    difficulty_gain: float = 0.0
    flip_persistence: float = 0.0
    flip90_share: float = 0.0
    scale_bias_rel: float = 0.0
    confusion_rate: float = 0.0
    miss_rate: float = 0.0
    miss_occlusion: float = 0.0
    miss_truncation: float = 0.0
    miss_small: float = 0.0
    rare_rate: float = 0.0
    rare_keep: float = 0.25
    fp_rate: float = 0.0
    code_sigma: float = 0.0
    score_sigma: float = 0.0
    min_visible: float = 0.15
    min_box: float = 0.012
    jitter_corr: float = 0.0

    def to_json(self) -> dict:
        """Every field by name."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


LOW = NoiseProfile(box_rel=0.02, centre_rel=0.01, rot_deg=2.0, yaw_deg=4.0, rot_bias_deg=2.0,
                   difficulty_gain=1.0, flip_rate=0.05, flip_persistence=0.5,
                   flip90_share=0.3, scale_rel=0.05, scale_bias_rel=0.05, confusion_rate=0.02,
                   miss_rate=0.02, miss_occlusion=0.2, miss_truncation=0.1, miss_small=0.05,
                   fp_rate=0.03, code_sigma=0.03, score_sigma=0.05)
MEDIUM = replace(LOW, box_rel=0.04, centre_rel=0.02, rot_deg=3.0, yaw_deg=6.0,
                 rot_bias_deg=3.0, difficulty_gain=1.0, flip_rate=0.12, flip_persistence=0.6,
                 scale_rel=0.10, scale_bias_rel=0.08, confusion_rate=0.05, miss_rate=0.03,
                 miss_occlusion=0.25, miss_truncation=0.1, miss_small=0.08, rare_rate=0.04,
                 fp_rate=0.12, code_sigma=0.06, score_sigma=0.08, box_outlier_rate=0.01,
                 scale_outlier_rate=0.01)
HIGH = replace(MEDIUM, box_rel=0.07, centre_rel=0.04, rot_deg=4.0, yaw_deg=10.0,
               rot_bias_deg=5.0, difficulty_gain=1.2, flip_rate=0.25, flip_persistence=0.67,
               flip90_share=0.35, scale_rel=0.15, scale_bias_rel=0.15, confusion_rate=0.10,
               miss_rate=0.05, miss_occlusion=0.35, miss_truncation=0.15, miss_small=0.1,
               rare_rate=0.06, rare_keep=0.2, fp_rate=0.35, code_sigma=0.10, score_sigma=0.10,
               box_outlier_rate=0.03, scale_outlier_rate=0.03, min_visible=0.2)

MASK2CAD = replace(HIGH, rot_deg=8.0, yaw_deg=25.0, rare_rate=0.4, box_rel=0.10,
                   scale_rel=0.25, scale_bias_rel=0.20)
"""Calibrated so that the per-frame baselines and the paper's own formulation score on it
what the paper measured on real Scan2CAD videos (METHOD.md; class / global average %):

=========  ===========  ======================================
row        the paper    ``mask2cad``, calibration seeds 100-115
=========  ===========  ======================================
b1         33.7 / 41.2  37.7 / 41.2
b5         11.6 / 16.0  11.9 / 15.0
paper-gd   30.7 / 38.6  31.7 / 35.0
=========  ===========  ======================================

It starts from ``high``. Three groups of fields were searched, one per row: per-frame rotation
noise and the share of rarely detected objects (b1), box and scale noise (b5 against b1), and
``jitter_corr`` (paper-gd against b1; it stayed at ``high``'s 0, which fitted better than 0.5).
The staged search tried yaw 15 / 25 / 35 degrees; box, scale and scale-bias noise 0.07-0.15,
0.15-0.3, 0.15-0.3; rare objects 0.06 / 0.2 / 0.3 / 0.4; rotation bias 5 / 12 degrees (kept
at 5); jitter 0 / 0.5. The choice minimised the summed squared log ratio to the paper's six
numbers (class and global averages of the three rows); method F was not one of them.

Sixteen videos were too few for a precise fit: on 60 fresh videos (seeds 100-159) the same
profile gives b1 44.5 / 48.0, b5 12.0 / 15.7 and paper-gd 25.4 / 29.3, so the simulated
per-frame network is better than the real one with the ground-truth depth (b1) and the
multi-view reference does worse than the paper's (paper-gd). A staged search on those 60
videos found b1 insensitive to the rotation noise (yaw 25-40 degrees: 42.4-44.4; rotation
bias 2-12 degrees: 43.6-44.7; jitter correlation 0-0.85: 42.0-45.0; not explained: perhaps
because duplicate removal keeps one candidate per 40-degree cluster, so noisier rotations also
give more candidates); only fewer detections (``rare_rate`` 0.2-0.4: 52.4-43.6) lower it, and
they lower paper-gd as well. The profile was left as fitted. paper-gd runs on the project's
tracker, so it moves with it: on seeds 0-99 it went from 23.6 to 27.1 when merge-and-verify
and single-detection tracks came in (b1 and b5 do not use the tracker's merging)."""

HARSH = replace(MASK2CAD, flip_rate=0.35, fp_rate=0.6, confusion_rate=0.15,
                scale_bias_rel=0.30, miss_rate=0.10)
"""A stress test beyond the calibration: ``mask2cad`` with more flips (0.25 -> 0.35 of the
frames), false positives (0.35 -> 0.6 per frame), class confusions (0.10 -> 0.15), per-object
scale bias (0.20 -> 0.30) and misses (0.05 -> 0.10). Nothing was fitted to it."""

PROFILES: dict[str, NoiseProfile] = {
    "clean": NoiseProfile(),
    "low": LOW,
    "medium": MEDIUM,
    "high": HIGH,
    "mask2cad": MASK2CAD,
    "harsh": HARSH,
    "noisy": NoiseProfile(box_px=4.0, centre_px=3.0, rot_deg=5.0, scale_rel=0.05),
    "outliers": NoiseProfile(box_px=1.0, centre_px=1.0, rot_deg=1.0, scale_rel=0.01,
                             flip_rate=0.2 / 3, box_outlier_rate=0.2 / 3,
                             scale_outlier_rate=0.2 / 3),
}
"""Named profiles. ``clean``: exact, every visible object detected, no false positives.
``low`` / ``medium`` / ``high``: increasingly harsh detector errors of every kind, but even
``high`` is a far better per-frame network than the paper's (b1 reaches about 80 % on it, the
real Mask2CAD 33.7 %). ``mask2cad``: the noisiest realistic profile, calibrated to the paper's
real per-frame numbers (see ``MASK2CAD``). ``harsh``: harsher than ``mask2cad``, a stress
test (see ``HARSH``). ``noisy`` and ``outliers``: Gaussian jitter only /
20 % outlier frames, kept from the first simulator for the solver tests."""

CONFUSABLE = {
    "chair": ("sofa", "table"), "table": ("cabinet", "nightstand", "chair"),
    "cabinet": ("bookshelf", "nightstand", "table"), "bookshelf": ("cabinet",),
    "sofa": ("chair", "bed"), "bed": ("sofa",), "display": ("cabinet", "table"),
    "trashbin": ("cabinet", "plant"), "bathtub": ("cabinet", "sofa"),
    "nightstand": ("cabinet", "table"), "lamp": ("plant",), "plant": ("lamp", "trashbin"),
}
"""class -> classes a detector plausibly reports instead."""


def get_profile(profile: str | NoiseProfile) -> NoiseProfile:
    """A profile by name, or the profile itself."""
    if isinstance(profile, NoiseProfile):
        return profile
    if profile not in PROFILES:
        raise Vid2CadError(f"unknown noise profile {profile!r}; expected one of "
                           f"{', '.join(PROFILES)}")
    return PROFILES[profile]


@dataclass
class ObjectNoise:
    """The persistent part of the errors on one object.

    Attributes:
        yaw_bias: constant yaw error, radians; scale_bias: (3,) constant log-scale error.
        rare: whether the detector rarely fires on it; confuser: the class it is mistaken for.
        flip: current flip state (0: none, 1: +90, 2: 180, 3: -90 degrees about up).
        jitter: the last standard-normal draw of each jitter channel (``NoiseProfile.
            jitter_corr``), by channel name.
    """

    yaw_bias: float
    scale_bias: np.ndarray
    rare: bool
    confuser: str
    flip: int = 0
    jitter: dict = field(default_factory=dict)

    def normal(self, rng: np.random.Generator, channel: str, k: int,
               rho: float) -> np.ndarray:
        """(k,) standard-normal jitter of ``channel``, correlated ``rho`` with its last draw
        (the same random numbers as ``rng.standard_normal(k)`` when ``rho`` is 0)."""
        z = rng.standard_normal(k)
        last = self.jitter.get(channel)
        if rho > 0 and last is not None:
            z = rho * last + np.sqrt(1.0 - rho * rho) * z
        self.jitter[channel] = z
        return z


def init_object_noise(rng: np.random.Generator, p: NoiseProfile, cls: str,
                      classes: list[str]) -> ObjectNoise:
    """Draw the persistent errors of one object of class ``cls``."""
    yaw = np.deg2rad(p.rot_bias_deg) * rng.standard_normal()
    common = rng.normal(0, p.scale_bias_rel)
    bias = common + rng.normal(0, p.scale_bias_rel / 2, 3)
    options = [c for c in CONFUSABLE.get(cls, ()) if c in classes and c != cls]
    options = options or [c for c in classes if c != cls] or [cls]
    state = ObjectNoise(float(yaw), bias, bool(rng.random() < p.rare_rate),
                        options[int(rng.integers(len(options)))])
    state.flip = _new_flip(rng, p) if rng.random() < p.flip_rate else 0
    return state


def _new_flip(rng: np.random.Generator, p: NoiseProfile) -> int:
    if rng.random() < p.flip90_share:
        return int(rng.choice([1, 3]))
    return 2


def step_flip(rng: np.random.Generator, p: NoiseProfile, state: ObjectNoise) -> None:
    """Advance the flip Markov chain by one frame (stationary flipped fraction flip_rate)."""
    f, rho = p.flip_rate, p.flip_persistence
    if state.flip == 0:
        if rng.random() < f * (1 - rho):
            state.flip = _new_flip(rng, p)
    elif rng.random() < (1 - f) * (1 - rho):
        state.flip = 0


def small_rotation(rng: np.random.Generator, deg: float,
                   z: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) rotation by a Gaussian axis-angle vector of std ``deg`` degrees per axis
    (``z``: its (3,) standard-normal draw, else a fresh one)."""
    w = np.deg2rad(deg) * (rng.standard_normal(3) if z is None else z)
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * Kx + (1 - np.cos(theta)) * Kx @ Kx


def detect_probability(p: NoiseProfile, occlusion: float, truncation: float,
                       side: float, width: int, state: ObjectNoise) -> float:
    """Probability of detecting a visible object (side: smallest visible box side, px)."""
    small = float(np.clip(1.0 - (side / width - 0.01) / 0.09, 0.0, 1.0))
    miss = p.miss_rate + p.miss_occlusion * occlusion + p.miss_truncation * truncation + \
        p.miss_small * small
    keep = 1.0 - float(np.clip(miss, 0.0, 0.95))
    return keep * (p.rare_keep if state.rare else 1.0)


def jitter_box(rng: np.random.Generator, p: NoiseProfile, box: np.ndarray, gain: float,
               width: int, state: ObjectNoise) -> np.ndarray:
    """(4,) ``box`` with side noise (std grows with ``gain``) and occasional displacement."""
    w, h = box[2] - box[0], box[3] - box[1]
    sigma = np.array([w, h, w, h]) * p.box_rel * gain + p.box_px
    out = box + state.normal(rng, "box", 4, p.jitter_corr) * sigma
    if rng.random() < p.box_outlier_rate:
        out = out + rng.choice([-1, 1], 2).repeat(2)[[0, 2, 1, 3]] * \
            rng.uniform(40, 80) * width / 640
    if out[2] - out[0] < 2 or out[3] - out[1] < 2:
        return box.copy()
    return out


def jitter_centre(rng: np.random.Generator, p: NoiseProfile, centre: np.ndarray,
                  box: np.ndarray, gain: float, state: ObjectNoise) -> np.ndarray:
    """(2,) centre with noise proportional to the box size."""
    size = np.array([box[2] - box[0], box[3] - box[1]])
    z = state.normal(rng, "centre", 2, p.jitter_corr)
    return centre + z * (size * p.centre_rel * gain + p.centre_px)


def predict_rotation(rng: np.random.Generator, p: NoiseProfile, R_cam: np.ndarray,
                     gain: float, state: ObjectNoise) -> np.ndarray:
    """(3, 3) predicted CAD -> camera rotation from the true one: bias, yaw noise and the
    current flip about the CAD up axis (right-multiplied), then isotropic noise."""
    yaw = state.yaw_bias + np.deg2rad(p.yaw_deg) * gain * \
        state.normal(rng, "yaw", 1, p.jitter_corr)[0]
    R = R_cam @ rot_y(yaw + state.flip * np.pi / 2)
    return R @ small_rotation(rng, p.rot_deg * gain, state.normal(rng, "rot", 3, p.jitter_corr))


def predict_scale(rng: np.random.Generator, p: NoiseProfile, s: np.ndarray,
                  state: ObjectNoise) -> np.ndarray:
    """(3,) predicted scale: bias, log-normal noise and occasional 1.5-2x outliers."""
    out = s * np.exp(state.scale_bias + p.scale_rel * state.normal(rng, "scale", 3,
                                                                      p.jitter_corr))
    if rng.random() < p.scale_outlier_rate:
        out = out * rng.uniform(1.5, 2.0)
    return out


def true_score(rng: np.random.Generator, p: NoiseProfile, occlusion: float,
               truncation: float, side: float, width: int, confused: bool) -> float:
    """Score of a true detection: high, lower when occluded / truncated / small / confused."""
    small = float(np.clip(1.0 - (side / width - 0.01) / 0.09, 0.0, 1.0))
    s = 0.95 - 0.35 * occlusion - 0.25 * truncation - 0.15 * small - 0.1 * confused
    return float(np.clip(s + p.score_sigma * rng.standard_normal(), 0.05, 0.99))


def false_score(rng: np.random.Generator) -> float:
    """Score of a false positive (mean about 0.25)."""
    return float(0.05 + 0.6 * rng.beta(2.0, 4.0))
