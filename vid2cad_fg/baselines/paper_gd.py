"""The paper's objective minimised by gradient descent from its constant start (method paper-gd).

Objective (paper eq. 10 plus the scale term eq. 9), true L1 / Frobenius norms, no Huber::

    L = sum_i a_kappa ||(kappa_i - c_i) / u_i||_1
          + a_t ||o_i + beta_i E_R^T K^-1 [kappa_i; 1] - t||_1
          + a_R ||R_i - E_R R S*||_F            (S*: closest symmetric copy; inf: up axis)
          + a_sb sum_sides |side_i(R, t, s) - b_i| / u_i   (solver.use_box_term)
          + a_s ||s - s_i||_1                              (solver.use_scale_prior)

``u_i`` is the image size (W, H) when ``solver.image_units`` is ``normalized``, else 1 (pixels).
Start: t = 0, s = 1, R = I (q = [1, 0, 0, 0]), kappa_i = image centre, beta_i = 1 m. Hard
constraints by projection after every step: q renormalised, beta_i clamped to ``min_depth``
(0.1 m); one more, not in the paper: s >= :data:`MIN_SCALE` (the box term needs s > 0).
Gradients are analytic (sign(r)^T J and r^T J / ||r|| from the residual functions of
``vid2cad_fg.graph.factors``), vectorised over frames. The optimiser (Adam with per-parameter
step sizes, a warm-up and a cosine decay) and why it needs each part: :func:`solve_object_gd`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import matrix_to_quat, quat_to_matrix
from ..core.rays import centre_rays, geometry_status
from ..graph.factors.box import box_mask, box_residual
from ..graph.factors.rotation import rotation_residual, rows_per_frame
from ..graph.problem import ObjectProblem
from ..graph.solve import ObjectResult

MIN_SCALE = 1e-3          # scale is kept >= this by projection (the box term takes log s)
START_DEPTH = 1.0         # metres: the paper's beta_i initialisation
CONVERGENCE_WINDOW = 100  # steps over which the objective must change < CONVERGENCE_RTOL
CONVERGENCE_RTOL = 1e-6
BETAS = (0.9, 0.999)      # Adam moment decay rates
ADAM_EPS = 1e-8
FINAL_LR_FRACTION = 1e-3  # the learning rate decays (cosine) from lr to lr * this
BOX_WARMUP = 1 / 3        # fraction of the iterations before the box term may turn R
VARIABLES = ("q", "t", "s", "kappa", "beta")
# Adam step = lr * STEP_SCALE * (normalised moment); kappa steps are fractions of the image size
STEP_SCALE = {"q": 1.0, "t": 10.0, "s": 1.0, "kappa": 3.0, "beta": 10.0}


@dataclass
class GdData:
    """Constant arrays of one object's objective.

    Attributes:
        A: (N, 3, 3) pixel -> world direction ``E_R^T K^-1``. origins: (N, 3) camera centres.
        units: (N, 2) image-unit divisors. box_mask: (N, 4) sides that count.
        use_box, use_scale: which optional terms are on (use_scale needs a predicted scale).
    """

    problem: ObjectProblem
    weights: dict
    symmetry: str
    A: np.ndarray
    origins: np.ndarray
    units: np.ndarray
    box_mask: np.ndarray
    near: float
    min_depth: float
    use_box: bool
    use_scale: bool


@dataclass
class GdState:
    """Variables: q (4,) wxyz, t (3,) box centre, s (3,), kappa (N, 2) pixels, beta (N,) m."""

    q: np.ndarray
    t: np.ndarray
    s: np.ndarray
    kappa: np.ndarray
    beta: np.ndarray

    def copy(self) -> GdState:
        """A deep copy."""
        return GdState(*(np.array(a, dtype=float) for a in
                         (self.q, self.t, self.s, self.kappa, self.beta)))


def solve_object_gd(problem: ObjectProblem, cfg: dict) -> ObjectResult:
    """Minimise the paper's objective by Adam from the paper's constant initialisation.

    Settings: ``paper_gd.learning_rate`` (lr) and ``paper_gd.iterations``; the rest are the
    module constants. ``status`` is ``converged`` when the objective varied by less than
    1e-6 (relative) over the last 100 steps, else ``max-iterations``; a degenerate view
    geometry (one frame, static camera, collinear rays) is named instead, as the fg solver
    does. ``t`` is the CAD origin, ``centre - R diag(s) c``.

    What it needed to converge from the constant start (found on 16 noise-free and 16 noisy
    -- 4 px boxes, 3 px centres, 5 deg, 5 % scale -- 20-view canonical-box objects with
    cameras 2-4 m away, 8 each for rot2 / rot4 / inf, pixel units and the box term off, and
    the 40 objects of 8 noisy ``synth_video`` scenes with their CAD meshes, 7-30 views each):

    * Adam, not plain gradient descent. The gradient magnitudes differ by ~1e4 between kappa
      and t; plain GD with lr 1e-5 / 1e-4 is still > 1 m and > 90 deg off after 3000 steps,
      lr 1e-3 reaches ~4 cm but keeps one 107 deg flip in 6.
    * A warm-up in which the box term's gradient does not reach R (the first
      :data:`BOX_WARMUP` of the steps; it does move t and s, and the objective is unchanged).
      At the paper's weights the L1 box term's pull on R is ~30x the rotation term's, and
      while t is still wrong it locks R into a box-symmetric local minimum 80-180 deg off:
      without the warm-up 0 / 12 canonical objects and 6 / 40 scene objects end within
      20 deg. Switching the whole box term off during the warm-up instead fixes R but lets
      t drift along the rays of low-parallax objects (one scene object ended 33 deg off);
      ramping its weight up fails like no warm-up (26 / 40). Warm-ups of 0.2-0.5 of the
      steps all give 40 / 40; 0.1 gives 39 / 40.
    * Per-parameter step sizes (:data:`STEP_SCALE`): kappa steps in fractions of the image
      size (in pixels lr 0.01 is 0.01 px per step and kappa never arrives), t and beta at
      10 lr. In normalized image units a pixel of kappa costs a_kappa / W, less than the
      a_t beta / f it saves in l_t, so kappa_i follows the projection of t (l_t ~ 0) and t is
      pulled only through the auxiliaries, at ~1 mm per step with uniform steps: then 14 / 40
      scene objects end within 20 cm, and 10 / 12 canonical ones within 5 cm.
    * A cosine learning-rate decay to lr * :data:`FINAL_LR_FRACTION`: at a constant lr the L1
      objective keeps oscillating (noise-free final cost ~10x higher).

    With all four: 16 / 16 noise-free and 16 / 16 noisy canonical objects within 5 cm / 5 deg
    / 5 % (noisy: ~1 cm, 1-2 deg, 1 %; final objective within 0.4 % of Adam restarted from
    the fg solution), 8 / 8 for rot2, inf, pixel units and no box term, 40 / 40 scene
    objects within 20 cm / 20 deg / 20 %. Symmetric objects do stop in local minima:
    noise-free, 2-4 rot4 / inf objects in 8 end at an objective of 1-4 instead of ~0.02
    (still <= 2 deg off), and 2 noisy rot4 objects in 8 end 3-6 deg off at an objective
    ~40 % above the one reached from the fg solution. The 1e-6 criterion is not met in 3000
    (nor 10000) steps: on the L1 terms Adam keeps the objective fluctuating by 0.3-1.5 %
    over the last 100 steps (noisy), so the status is ``max-iterations`` in practice.
    Cost: ~0.8 s per 20-frame object (3000 steps, one core).
    """
    data = gd_data(problem, cfg)
    gd = cfg["paper_gd"]
    state, cost0, cost, iterations, converged = adam(
        data, initial_state(problem), float(gd["learning_rate"]), int(gd["iterations"]))
    origins, dirs = centre_rays(problem.K, problem.T_cw, problem.centres)
    deg = cfg["degenerate"]
    status = (geometry_status(origins, dirs, deg["min_baseline"], deg["min_parallax_deg"])
              or ("converged" if converged else "max-iterations"))
    if not (np.isfinite(cost) and all(np.isfinite(getattr(state, k)).all()
                                      for k in VARIABLES)):
        state, cost, status = initial_state(problem), cost0, "numerical-failure"
    return result_of(problem, state, status, cost, cost0, iterations)


def gd_data(problem: ObjectProblem, cfg: dict) -> GdData:
    """Precompute the constant arrays of ``problem``'s objective under ``cfg``."""
    sol = cfg["solver"]
    E_R, e_t = problem.T_cw[:, :3, :3], problem.T_cw[:, :3, 3]
    A = np.swapaxes(E_R, 1, 2) @ np.linalg.inv(problem.K)
    origins = -np.einsum("nji,nj->ni", E_R, e_t)
    units = problem.size.copy() if sol["image_units"] == "normalized" else np.ones((problem.n, 2))
    mask = box_mask(problem.boxes, problem.size[:, 0], problem.size[:, 1], problem.box_kind,
                    cfg["modal"]["border_margin"])
    return GdData(problem=problem, weights=dict(cfg["weights"]),
                  symmetry=problem.symmetry if sol["use_symmetry"] else "none",
                  A=A, origins=origins, units=units, box_mask=mask,
                  near=float(sol["near_clip"]), min_depth=float(sol["min_depth"]),
                  use_box=bool(sol["use_box_term"]),
                  use_scale=bool(sol["use_scale_prior"]) and bool(problem.has_scale.any()))


def initial_state(problem: ObjectProblem) -> GdState:
    """The paper's constant start: t = 0, s = 1, R = I, kappa_i = image centre, beta_i = 1 m."""
    return GdState(q=np.array([1.0, 0.0, 0.0, 0.0]), t=np.zeros(3), s=np.ones(3),
                   kappa=problem.size / 2.0, beta=np.full(problem.n, START_DEPTH))


def objective(data: GdData, x: GdState) -> float:
    """The objective L at ``x`` (no gradient)."""
    return objective_and_gradient(data, x, gradient=False)[0]


def objective_and_gradient(data: GdData, x: GdState, gradient: bool = True,
                           box_rotation: bool = True) -> tuple[float, GdState | None]:
    """L at ``x`` and its (sub)gradient w.r.t. every variable, as a :class:`GdState`.

    The quaternion gradient is the Euclidean gradient of ``L(R(q / |q|))`` at unit ``q``
    (tangent to the unit sphere). Where an L1 / Frobenius term is exactly 0 its subgradient
    0 is taken. ``box_rotation=False`` leaves the box term's share out of the rotation
    gradient (the warm-up of :func:`adam`); the cost is the full objective either way.
    """
    p, w = data.problem, data.weights
    R = quat_to_matrix(x.q)
    g = GdState(np.zeros(4), np.zeros(3), np.zeros(3), np.zeros_like(x.kappa),
                np.zeros_like(x.beta))
    g_rot = np.zeros(3)
    cost = _centre_terms(data, x, g)
    cost += _rotation_term(data, R, g_rot)
    if data.use_box:
        cost += _box_term(data, R, x, g, g_rot if box_rotation else np.zeros(3), gradient)
    if data.use_scale:
        r = x.s[None, :] - p.scales[p.has_scale]
        cost += w["s"] * np.abs(r).sum()
        g.s += w["s"] * np.sign(r).sum(0)
    if not gradient:
        return float(cost), None
    g.q = 2.0 * _left_matrix(x.q)[:, 1:] @ g_rot
    return float(cost), g


def _centre_terms(data: GdData, x: GdState, g: GdState) -> float:
    """l_kappa and l_t of every frame; adds their gradients to ``g``."""
    p, w = data.problem, data.weights
    rk = (x.kappa - p.centres) / data.units
    ray = data.A[:, :, :2] @ x.kappa[..., None]
    ray = ray[..., 0] + data.A[:, :, 2]                               # (N, 3) unnormalised
    rt = data.origins + x.beta[:, None] * ray - x.t
    st = np.sign(rt)
    g.kappa += w["kappa"] * np.sign(rk) / data.units
    g.kappa += w["t"] * x.beta[:, None] * np.einsum("nij,ni->nj", data.A[:, :, :2], st)
    g.beta += w["t"] * np.einsum("ni,ni->n", st, ray)
    g.t -= w["t"] * st.sum(0)
    return w["kappa"] * np.abs(rk).sum() + w["t"] * np.abs(rt).sum()


def _rotation_term(data: GdData, R: np.ndarray, g_rot: np.ndarray) -> float:
    """Frobenius l_R over frames with a rotation; adds the right-perturbation gradient."""
    p = data.problem
    has = p.has_rotation
    if not has.any():
        return 0.0
    r, J = rotation_residual(R, p.T_cw[has, :3, :3], p.rotations[has], data.symmetry)
    rows = rows_per_frame(data.symmetry)
    r = r.reshape(-1, rows)
    norm = np.linalg.norm(r, axis=1)
    unit = np.divide(r, norm[:, None], out=np.zeros_like(r), where=norm[:, None] > 0)
    g_rot += data.weights["R"] * (unit.reshape(-1) @ J)
    return data.weights["R"] * norm.sum()


def _box_term(data: GdData, R: np.ndarray, x: GdState, g: GdState, g_rot: np.ndarray,
              gradient: bool) -> float:
    """L1 box term in image units; adds its gradients (scale: chain rule through log s)."""
    p, a = data.problem, data.weights["sb"]
    r, jac = box_residual(R, x.t, np.log(x.s), p.verts, p.K, p.T_cw, p.boxes, data.box_mask,
                          data.near, gradient)
    u4 = np.tile(data.units, (1, 2)).reshape(-1)
    if gradient:
        J_rot, J_t, J_ls = jac
        e = a * np.sign(r) / u4
        g_rot += e @ J_rot
        g.t += e @ J_t
        g.s += (e @ J_ls) / x.s
    return a * np.abs(r / u4).sum()


def _left_matrix(q: np.ndarray) -> np.ndarray:
    """(4, 4) matrix of ``p -> q * p`` (Hamilton product, wxyz)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def project(data: GdData, x: GdState) -> GdState:
    """The hard constraints: unit quaternion, beta_i >= min_depth, s >= MIN_SCALE (in place)."""
    x.q /= np.linalg.norm(x.q)
    np.maximum(x.beta, data.min_depth, out=x.beta)
    np.maximum(x.s, MIN_SCALE, out=x.s)
    return x


def adam(data: GdData, x: GdState, lr: float, iterations: int):
    """Adam from ``x`` with the schedule of :func:`solve_object_gd`.

    Returns (state, initial cost, final cost, steps taken, converged); costs are of the
    full objective.
    """
    m = {k: np.zeros_like(getattr(x, k)) for k in VARIABLES}
    v = {k: np.zeros_like(getattr(x, k)) for k in VARIABLES}
    scale = dict(STEP_SCALE, kappa=STEP_SCALE["kappa"] * data.problem.size)
    x = project(data, x.copy())
    cost0, history, steps = objective(data, x), [], 0
    warmup = int(BOX_WARMUP * iterations)
    while steps < iterations and not (steps > warmup and _converged(history)):
        steps += 1
        cost, g = objective_and_gradient(data, x, box_rotation=steps > warmup)
        history.append(cost)
        rate = lr * _cosine(steps, iterations)
        for k in VARIABLES:
            gk = getattr(g, k)
            m[k] = BETAS[0] * m[k] + (1 - BETAS[0]) * gk
            v[k] = BETAS[1] * v[k] + (1 - BETAS[1]) * gk * gk
            step = (m[k] / (1 - BETAS[0] ** steps)) / (
                np.sqrt(v[k] / (1 - BETAS[1] ** steps)) + ADAM_EPS)
            setattr(x, k, getattr(x, k) - rate * scale[k] * step)
        project(data, x)
    return x, cost0, objective(data, x), steps, _converged(history)


def _cosine(it: int, total: int) -> float:
    f = FINAL_LR_FRACTION
    return f + (1 - f) * 0.5 * (1 + np.cos(np.pi * min(it, total) / max(total, 1)))


def _converged(history: list[float]) -> bool:
    """The objective varied by < CONVERGENCE_RTOL (relative) over the last window."""
    if len(history) <= CONVERGENCE_WINDOW:
        return False
    window = np.asarray(history[-CONVERGENCE_WINDOW - 1:])
    if not np.all(np.isfinite(window)):
        return False
    return bool(window.max() - window.min() <= CONVERGENCE_RTOL * max(window.min(), 1e-12))


def result_of(problem: ObjectProblem, x: GdState, status: str, cost: float,
              initial_cost: float, iterations: int) -> ObjectResult:
    """The :class:`ObjectResult` of a state (``t`` is the CAD origin)."""
    R = quat_to_matrix(x.q)
    t = x.t - R @ (x.s * problem.box_centre)
    return ObjectResult(R=R, centre=x.t.copy(), s=x.s.copy(), t=t, q=matrix_to_quat(R),
                        status=status, cost=float(cost), initial_cost=float(initial_cost),
                        iterations=int(iterations))
