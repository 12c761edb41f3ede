"""The task library of the low-level layer (Section 5.1): each task returns its QP rows.

A task turns a :class:`~canopies_drake.kinematics.KinematicState` (and, for operational tasks,
the references in :class:`TaskInputs`) into rows ``lower <= A q̇ <= upper`` over the 18
commanded velocities. Tasks know nothing of solvers; the cascade only stacks rows.

Conventions, derived from each task's stated intent (the paper's printed signs differ in places):

* CBF rows. A safety task keeps h(q) >= 0 with ḣ >= −φ h (Eq. 6 with α(h) = h). For a task
  value σ with Jacobian J = ∂σ/∂q and a minimum σ_min, h = σ − σ_min and the row is
  J q̇ >= −φ (σ − σ_min); for a maximum, h = σ_max − σ and −J q̇ >= −φ (σ_max − σ).
  The paper's self-collision CBF h = σ_min − σ and Jacobians −n̂ᵀJ are sign slips: with
  those, the robot would be pushed *into* collision. In discrete time (period T) the row keeps
  h >= 0 exactly for linear σ when φ T <= 1 and approximately otherwise.
* Distances: virtual wall σ = n̂ᵀ(p_j − p¹), J = n̂ᵀ J_p (Eq. 16, sign fixed); point–point
  σ = ‖p_j − p_l‖, J = n̂ᵀ (J_j − J_l) with n̂ = (p_j − p_l)/σ (Eq. 19, sign fixed); point–segment
  and point–box use the closest point of the segment or box surface as p_l, whose Jacobian is
  that of the obstacle point coinciding with it (exact for the distance's gradient).
* Admittance (Eqs. 23–29). h_ext is the wrench applied *to* the tool by the environment or the
  operator, [f; τ] in W at the TCP (the compensated F/T reading, see
  :mod:`canopies_drake.station.wrist_ft`). The desired behaviour is that of a mass–spring–damper
  pushed by h_ext: K_m (a − a_d) + K_d (v − v_d) + K_p (x − x_d) = h_ext, i.e. K_m ã + K_d ṽ +
  K_p ρ̃ = −h_ext with the paper's error signs (ã = a_d − a, ...). With a ≈ (v − v_prev)/T:
  (K_m/T + K_d) J q̇ = K_m a_d + (K_m/T) v_prev + K_d v_d + K_p ρ̃ + h_ext. The paper's γ and
  right-hand side −γ − h have slipped signs: with them a push would move the tool *against*
  the push. ρ̃ is [p_d − p; vec(o_d ∗ o⁻¹)] with the quaternion product's scalar part >= 0.
* Hand-guiding (Eq. 30) is the admittance with K_p = 0, a_d = v_d = 0:
  (K_m/T + K_d) J q̇ = (K_m/T) v_prev + h_ext.
* Singularity damping (not in the paper), on hand-guided sides only. Eq. (30) as exact rows
  asks for unbounded joint rates where J loses rank (the operator drags the elbow straight or
  folds the arm against a wall): only the velocity limits bound them, and the level then flips
  between saturated solutions every tick, a chatter that also drags the CBF points across their
  thresholds. So the rows get the slack weight
  w = δ / (2 λ² D_t²), with δ the solver's damping (Q_i = δ I) and D_t = K_m/T + K_d of the
  translational rows: the level's cost δ/2 |q̇|² + w |D J q̇ − b|² is then D_t² w times the
  damped least squares |J q̇ − b/D|² + λ² |q̇|² in the translational rows (λ D_t/D_r in the
  rotational ones), which leaves a relative error λ²/σ² along a direction of J whose singular
  value σ is well above λ, and bounds the rates along one below it. λ = 0 keeps exact rows.
  A side that tracks its reference keeps the paper's exact rows (Eqs. 23–29), except close to
  a singularity of its arm: its stiffness holds the tool near a reachable reference, but while
  the other tool is guided the body moves under it, and holding the tool still in W can
  stretch the arm to its elbow singularity (joint 4 at 0), where exact rows ask for rates that
  grow as 1/σ and the level chatters at the velocity limits. So a tracked side is damped with
  the variable λ √(1 − (σ/ε)²) while σ, the smallest singular value of its arm's 6 x 7
  Jacobian (rows [v; ω], the seven arm columns), is below ε (``singularity_threshold``), the
  singularity-robust damping of Chiaverini (1997); above ε, and with ε = 0, its rows stay
  exact.
* Joint limits (Eqs. 12–15) merge into one box row per joint:
  max(q̇_min, −φ (q − q_min)) <= q̇ <= min(q̇_max, φ (q_max − q)); when a joint is so far past
  a limit that the CBF asks for more than the velocity limit, both bounds become that limit
  (the fastest admissible recovery), so the row never crosses.
* Posture (Eqs. 31–32): q̇ = q̇_d + K_jc (q_d − q) on the torso and arm joints (16 columns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from canopies_drake.hqp.solver import DEFAULT_DAMPING
from canopies_drake.joint_order import NUM_COMMANDED, SIDES, arm_slice
from canopies_drake.kinematics import KinematicState

#: Measured-layout index of each commanded velocity's joint (base v has none: −1).
COMMAND_TO_MEASURED = np.array([-1, 2] + list(range(3, 19)))


class Rows:
    """QP rows ``lower <= A q̇ <= upper`` of one task, with its CBF values when it has any:
    ``h`` (m or rad, one per row) and ``h_min``, the threshold each h is measured above.
    ``weight`` is the rows' slack weight within their level (Q_w of Eq. 10; 1 by default)."""

    __slots__ = ("A", "lower", "upper", "h", "h_min", "weight")

    def __init__(self, A, lower, upper, h=None, h_min=None, weight=1.0):
        self.A, self.lower, self.upper, self.h, self.h_min = A, lower, upper, h, h_min
        self.weight = weight


@dataclass
class EndEffectorReference:
    """Desired pose, velocity [v; ω] and acceleration [a; α] of one end effector, in W."""

    p: np.ndarray
    quaternion_wxyz: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(6))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6))


@dataclass
class TaskInputs:
    """Per-tick inputs of the operational and optimisation tasks.

    ``wrench_W`` is h_ext per side, [f; τ] (N, N·m) applied to the tool, in W, at the TCP;
    ``ee_velocity_previous`` is v(t − T) per side, [v; ω] in W (the previous tick's commanded
    end-effector velocity); ``posture`` and ``posture_rate`` are q_d and q̇_d of the 16 torso
    and arm joints.
    """

    references: dict[str, EndEffectorReference] = field(default_factory=dict)
    wrench_W: dict[str, np.ndarray] = field(default_factory=dict)
    ee_velocity_previous: dict[str, np.ndarray] = field(default_factory=dict)
    posture: np.ndarray | None = None
    posture_rate: np.ndarray | None = None


# Quaternion helpers on Python floats: for 4-vectors that is several times faster than numpy.
def quaternion_multiply(a, b) -> tuple[float, float, float, float]:
    """Hamilton product a ∗ b of quaternions [w, x, y, z]."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def rotation_to_quaternion(R) -> np.ndarray:
    """[w, x, y, z] of rotation matrix R, with w >= 0 (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R).tolist()
    t = r00 + r11 + r22
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 >= r11 and r00 >= r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 >= r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return np.array(q) if q[0] >= 0 else -np.array(q)


def orientation_error(q_desired, R_actual) -> np.ndarray:
    """vec(o_d ∗ o⁻¹) (Eq. 24), the short way round: ≈ (θ/2)·axis in W for small errors."""
    w, x, y, z = rotation_to_quaternion(R_actual).tolist()
    e = quaternion_multiply(np.asarray(q_desired, float).tolist(), (w, -x, -y, -z))
    return np.array(e[1:]) if e[0] >= 0 else -np.array(e[1:])


class Task:
    """A task: ``rows(state, inputs)`` returns its :class:`Rows`; ``name`` labels diagnostics."""

    name = "task"

    def rows(self, state: KinematicState, inputs: TaskInputs) -> Rows:
        raise NotImplementedError


class JointLimits(Task):
    """Joint position limits as CBFs (Eqs. 12–14) merged with velocity limits (Eq. 15).

    ``position_lower/upper`` are in the measured layout's units per commanded joint (the base v
    entry is ignored: the base has no position limit along its heading); ``velocity_lower/
    upper`` are the 18 command limits.
    """

    name = "joint_limits"

    def __init__(self, position_lower, position_upper, velocity_lower, velocity_upper, gain):
        self.q_lo = np.asarray(position_lower, float)
        self.q_hi = np.asarray(position_upper, float)
        self.v_lo = np.asarray(velocity_lower, float)
        self.v_hi = np.asarray(velocity_upper, float)
        self.gain = gain
        if not (
            np.all(self.q_lo <= self.q_hi) and np.all(self.v_lo <= 0) and np.all(self.v_hi >= 0)
        ):
            raise ValueError("joint limits: expected lower <= upper and velocity limits around 0")
        self._A = np.eye(NUM_COMMANDED)
        self._A.setflags(write=False)  # constant identity rows: the solver's cached box path
        self._zeros = np.zeros(NUM_COMMANDED)

    def rows(self, state, inputs):
        lower, upper, h = np.empty(NUM_COMMANDED), np.empty(NUM_COMMANDED), np.empty(NUM_COMMANDED)
        _joint_limit_rows(
            state.q,
            COMMAND_TO_MEASURED,
            self.q_lo,
            self.q_hi,
            self.v_lo,
            self.v_hi,
            self.gain,
            lower,
            upper,
            h,
        )
        return Rows(self._A, lower, upper, h, self._zeros)


@numba.njit(cache=True)
def _joint_limit_rows(q, to_measured, q_lo, q_hi, v_lo, v_hi, gain, lower, upper, h):
    for j in range(len(lower)):
        lo, hi, hj = v_lo[j], v_hi[j], math.inf
        if to_measured[j] >= 0:
            qj = q[to_measured[j]]
            h_lo, h_hi = qj - q_lo[j], q_hi[j] - qj
            lo, hi, hj = max(lo, -gain * h_lo), min(hi, gain * h_hi), min(h_lo, h_hi)
        # Past a limit by more than one CBF step can undo at the velocity limit: recover at
        # the velocity limit (the bounds never cross).
        lo = min(lo, v_hi[j])
        hi = max(hi, v_lo[j], lo)
        lower[j], upper[j], h[j] = lo, hi, hj


class VirtualWalls(Task):
    """Virtual walls (Eqs. 16–18): each listed point stays ``min_distance`` on the normal side
    of a plane fixed in a robot frame (e.g. over the base), so the base's own motion does not
    count. ``walls`` is a list of (frame name, three plane points in that frame, point names)."""

    name = "virtual_walls"

    def __init__(self, walls, point_names, min_distance: float, gain: float):
        self.gain, self.min_distance = gain, min_distance
        self._walls = []
        for frame, plane, names in walls:
            p1, p2, p3 = (np.asarray(p, float) for p in plane)
            n = np.cross(p2 - p1, p3 - p1)
            self._walls.append(
                (frame, n / np.linalg.norm(n), p1, np.array([point_names.index(x) for x in names]))
            )
        m = sum(len(idx) for *_, idx in self._walls)
        # Constant rows' bounds, shared by every tick's Rows (read-only).
        self._inf, self._mins = np.full(m, np.inf), np.full(m, min_distance)
        self._inf.setflags(write=False)
        self._mins.setflags(write=False)

    def rows(self, state, inputs):
        A, sigma = [], []
        for frame, n_F, p1_F, idx in self._walls:
            F = state.frames[frame]
            a, d = np.empty((len(idx), state.J_W.shape[2])), np.empty(len(idx))
            _plane_distance_rows(
                state.p_W, state.J_W, idx, F.R_W @ n_F, F.p_W + F.R_W @ p1_F, F.p_W, F.J_W, a, d
            )
            A.append(a)
            sigma.append(d)
        A = A[0] if len(A) == 1 else np.vstack(A)
        h = (sigma[0] if len(sigma) == 1 else np.concatenate(sigma)) - self.min_distance
        return Rows(A, -self.gain * h, self._inf, h, self._mins)


@numba.njit(cache=True)
def _plane_distance_rows(P, J, idx, n, p1, p_F, J_F, A, dist):
    """Row r: signed distance n·(p − p¹) of point idx[r] from a plane moving with frame F, and
    its rate n·J_p − n·J_v(F) − ((p − p_F) × n)·J_ω(F)."""
    for r in range(len(idx)):
        p = P[idx[r]]
        dist[r] = n[0] * (p[0] - p1[0]) + n[1] * (p[1] - p1[1]) + n[2] * (p[2] - p1[2])
        l0, l1, l2 = p[0] - p_F[0], p[1] - p_F[1], p[2] - p_F[2]
        c0 = l1 * n[2] - l2 * n[1]
        c1 = l2 * n[0] - l0 * n[2]
        c2 = l0 * n[1] - l1 * n[0]
        Jp = J[idx[r]]
        for c in range(J.shape[2]):
            A[r, c] = (
                n[0] * (Jp[0, c] - J_F[0, c])
                + n[1] * (Jp[1, c] - J_F[1, c])
                + n[2] * (Jp[2, c] - J_F[2, c])
                - c0 * J_F[3, c]
                - c1 * J_F[4, c]
                - c2 * J_F[5, c]
            )


class SelfCollisions(Task):
    """Self-collision avoidance (Eqs. 19–21): each listed point keeps its pair's minimum
    distance from an obstacle point, segment (closest point: capsules, cylinders) or box
    surface. ``obstacles`` are :class:`~canopies_drake.scenarios.ObstacleConfig`; ``pairs`` is
    a list of (obstacle name, point names, minimum distance). All rows are computed at once: a
    point obstacle is a segment whose ends coincide."""

    name = "self_collisions"

    def __init__(self, obstacles, pairs, point_names, gain: float):
        self.gain = gain
        by_name = {o.name: o for o in obstacles}
        seg_rows, box_rows = [], {}
        for name, names, d_min in pairs:
            o = by_name[name]
            for point in names:
                i = point_names.index(point)
                if o.kind == "box":
                    box_rows.setdefault(name, []).append((i, d_min))
                else:
                    a = point_names.index(o.points[0])
                    b = point_names.index(o.points[-1])
                    seg_rows.append((i, a, b, d_min))
        seg = np.array(seg_rows, dtype=float).reshape(-1, 4)
        i, a, b = seg[:, :3].astype(int).T
        self._i, self._a, self._b = i, a, b
        self._boxes = [
            (
                by_name[n].frame,
                np.asarray(by_name[n].size, float) / 2,
                np.array([i for i, _ in rows]),
                np.array([d for _, d in rows]),
            )
            for n, rows in box_rows.items()
        ]
        self._mins = np.concatenate([seg[:, 3]] + [d for *_, d in self._boxes])
        self._inf = np.full(len(self._mins), np.inf)
        self._mins.setflags(write=False)
        self._inf.setflags(write=False)

    def rows(self, state, inputs):
        P, J = state.p_W, state.J_W
        m = len(self._i)
        A, dist = np.empty((m, J.shape[2])), np.empty(m)
        _segment_distance_rows(P, J, self._i, self._a, self._b, A, dist)
        if self._boxes:
            A, dist = [A], [dist]
            for frame, half, idx, _ in self._boxes:  # closest point of the box surface
                F = state.frames[frame]
                q = P[idx]
                closest = F.p_W + np.clip((q - F.p_W) @ F.R_W, -half, half) @ F.R_W.T
                # The box point at `closest` moves with F: J_v − [r]× J_ω.
                Jc = F.J_W[None, :3] - _skew_batch(closest - F.p_W) @ F.J_W[3:]
                d = q - closest
                norm = np.sqrt((d * d).sum(1))
                nb = d / np.maximum(norm, 1e-9)[:, None]
                A.append((nb[:, None, :] @ (J[idx] - Jc))[:, 0])
                dist.append(norm)
            A, dist = np.vstack(A), np.concatenate(dist)
        h = dist - self._mins
        return Rows(A, -self.gain * h, self._inf, h, self._mins)


@numba.njit(cache=True)
def _segment_distance_rows(P, J, i, a, b, A, dist):
    """Row r: distance from point i[r] to the segment P[a[r]]–P[b[r]] (a point when a = b) and
    its Jacobian n·(J_i − (1 − t) J_a − t J_b), t the closest point's parameter (clipped)."""
    for r in range(len(i)):
        p, pa, pb = P[i[r]], P[a[r]], P[b[r]]
        ab0, ab1, ab2 = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
        den = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
        t = 0.0
        if den > 1e-12:
            t = ((p[0] - pa[0]) * ab0 + (p[1] - pa[1]) * ab1 + (p[2] - pa[2]) * ab2) / den
            t = min(max(t, 0.0), 1.0)
        d0 = p[0] - pa[0] - t * ab0
        d1 = p[1] - pa[1] - t * ab1
        d2 = p[2] - pa[2] - t * ab2
        norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        dist[r] = norm
        s = 1.0 / max(norm, 1e-9)
        n0, n1, n2 = d0 * s, d1 * s, d2 * s
        Ji, Ja, Jb = J[i[r]], J[a[r]], J[b[r]]
        for c in range(J.shape[2]):
            A[r, c] = (
                n0 * (Ji[0, c] - (1 - t) * Ja[0, c] - t * Jb[0, c])
                + n1 * (Ji[1, c] - (1 - t) * Ja[1, c] - t * Jb[1, c])
                + n2 * (Ji[2, c] - (1 - t) * Ja[2, c] - t * Jb[2, c])
            )


def _skew_batch(r: np.ndarray) -> np.ndarray:
    S = np.zeros((len(r), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = -r[:, 2], r[:, 1], -r[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = r[:, 2], -r[:, 1], r[:, 0]
    return S


class Admittance(Task):
    """End-effector admittance (Eqs. 23–29, signs derived above): 6 equality rows per side.

    ``gains`` maps each side to (K_m, K_d, K_p) as 6-vectors (diagonals, [translational x3,
    rotational x3]); ``period`` is the control period T [s]; ``frames`` the end-effector frame
    of each side. :meth:`set_mode` switches one side between tracking its reference
    (autonomous) and hand-guiding (guided: K_p = 0, no reference, Section 5.2), the operational
    task switch of the high-level layer; :class:`HandGuiding` starts with every side guided.
    ``singularity_damping`` is λ of the damped least squares on the guided sides, and the
    largest λ of the tracked sides near a singularity of their arm, below the smallest singular
    value ``singularity_threshold`` of the arm's Jacobian (module docstring; 0: exact rows).
    """

    name = "admittance"
    track_reference = True

    def __init__(
        self,
        sides,
        gains,
        period: float,
        frames=None,
        singularity_damping=0.0,
        singularity_threshold=0.0,
    ):
        self.sides = tuple(sides)
        for key, value in (
            ("singularity_damping", singularity_damping),
            ("singularity_threshold", singularity_threshold),
        ):
            if not value >= 0:
                raise ValueError(f"admittance: {key} must be >= 0, got {value}")
        self.singularity_damping = float(singularity_damping)
        self.singularity_threshold = float(singularity_threshold)
        for s in self.sides:
            if s not in SIDES:
                raise ValueError(f"admittance: unknown side {s!r}, expected one of {SIDES}")
        self.period = period
        self.frames = frames or {s: f"{s}_tcp" for s in self.sides}
        self.gains = {s: tuple(np.asarray(g, float) for g in gains[s]) for s in self.sides}
        self.tracking = {s: self.track_reference for s in self.sides}
        self._update_derived()

    def set_mode(self, side: str, mass, damping, stiffness, track_reference: bool) -> None:
        """Sets ``side``'s gains and whether it tracks its reference (False: hand-guiding).
        Called with the mode and the very gain arrays already set, it does nothing (the
        controller calls it every tick)."""
        gains = self.gains[side]
        if (
            self.tracking[side] == track_reference
            and gains[0] is mass
            and gains[1] is damping
            and gains[2] is stiffness
        ):
            return
        self.tracking[side] = track_reference
        self.set_gains(side, mass, damping, stiffness)

    def set_gains(self, side: str, mass, damping, stiffness) -> None:
        """Changes K_m, K_d, K_p of ``side`` (6-vectors), e.g. when the FSM switches mode."""
        self.gains[side] = (
            np.asarray(mass, float),
            np.asarray(damping, float),
            np.asarray(stiffness, float),
        )
        self._update_derived()

    def _update_derived(self) -> None:
        # (K_m / T + K_d) and K_m / T per side, reused every tick.
        self._D = {s: m / self.period + d for s, (m, d, _) in self.gains.items()}
        self._Km_T = {s: m / self.period for s, (m, _, _) in self.gains.items()}
        # Damped least squares on the guided sides (module docstring). Exact rows keep the
        # scalar weight 1; a weight vector is read-only, so the solver checks it once.
        lam = self.singularity_damping
        damped = [s for s in self.sides if lam > 0.0 and not self.tracking[s]]
        self._weight = 1.0
        if damped:
            self._weight = np.concatenate(
                [
                    np.full(6, self._damped_weight(s, lam) if s in damped else 1.0)
                    for s in self.sides
                ]
            )
            self._weight.setflags(write=False)
        self._watched = [
            (k, s, arm_slice(s))
            for k, s in enumerate(self.sides)
            if self.tracking[s] and lam > 0.0 and self.singularity_threshold > 0.0
        ]

    def _damped_weight(self, side: str, lam: float) -> float:
        """The slack weight of damped least squares with λ = ``lam`` on ``side``'s rows, at most
        the exact rows' 1 (module docstring)."""
        return min(1.0, DEFAULT_DAMPING / (2.0 * lam**2 * self._D[side][0] ** 2))

    def _weights(self, state):
        """This tick's row weights: the fixed ones, with any tracked side whose arm is within
        ``singularity_threshold`` of a singularity damped by its variable λ."""
        weight = self._weight
        eps, lam = self.singularity_threshold, self.singularity_damping
        for k, side, arm in self._watched:
            J = state.frames[self.frames[side]].J_W[:, arm]
            sigma = _smallest_singular_value_below(J, eps)
            if sigma < eps:
                if not isinstance(weight, np.ndarray) or not weight.flags.writeable:
                    weight = np.broadcast_to(weight, (6 * len(self.sides),)).copy()
                weight[6 * k : 6 * k + 6] = self._damped_weight(
                    side, lam * math.sqrt(1.0 - (sigma / eps) ** 2)
                )
        return weight

    def rows(self, state, inputs):
        n = len(self.sides)
        A, b = np.empty((6 * n, NUM_COMMANDED)), np.empty(6 * n)
        zero = np.zeros(6)
        for k, side in enumerate(self.sides):
            K_m, K_d, K_p = self.gains[side]
            F = state.frames[self.frames[side]]
            v_prev = inputs.ee_velocity_previous.get(side, zero)
            wrench = inputs.wrench_W.get(side, zero)
            ref = inputs.references[side] if self.tracking[side] else None
            if ref is None:
                p_d, q_d, v_d, a_d = F.p_W, _IDENTITY_QUATERNION, zero, zero
            else:
                p_d, q_d, v_d = ref.p, np.asarray(ref.quaternion_wxyz, float), ref.velocity
                a_d = ref.acceleration
            _admittance_rows(
                F.J_W,
                F.R_W,
                F.p_W,
                self._D[side],
                self._Km_T[side],
                K_m,
                K_d,
                K_p,
                v_prev,
                wrench,
                p_d,
                q_d,
                v_d,
                a_d,
                ref is not None,
                A[6 * k : 6 * k + 6],
                b[6 * k : 6 * k + 6],
            )
        return Rows(A, b, b, weight=self._weights(state))


_IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])


def _smallest_singular_value_below(J: np.ndarray, eps: float) -> float:
    """σ_min of J (m x n, m <= n) if it is below ``eps``, else ``inf``. The Cholesky screen
    settles the common case; only when it fails is the SVD computed."""
    if _singular_values_at_least(J, eps):
        return math.inf
    return float(np.linalg.svd(J, compute_uv=False)[-1])


@numba.njit(cache=True)
def _singular_values_at_least(J, eps):
    """Whether every singular value of J (m x n, m <= n) is >= ``eps``: exactly when
    J Jᵀ − eps² I is positive semidefinite, tested by Cholesky (a few hundred flops for 6 x 7;
    a zero pivot counts as failed, so the caller's SVD decides the boundary case)."""
    m, n = J.shape
    L = np.empty((m, m))
    for i in range(m):
        for j in range(i + 1):
            v = 0.0
            for c in range(n):
                v += J[i, c] * J[j, c]
            L[i, j] = v
        L[i, i] -= eps * eps
    for j in range(m):
        d = L[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, m):
            v = L[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / d
    return True


@numba.njit(cache=True)
def _admittance_rows(
    J, R, p, D, Km_T, K_m, K_d, K_p, v_prev, wrench, p_d, q_d, v_d, a_d, track, A, b
):
    """(K_m/T + K_d) J q̇ = (K_m/T) v_prev + h_ext [+ K_m a_d + K_d v_d + K_p ρ̃ if track]."""
    for r in range(6):
        for c in range(J.shape[1]):
            A[r, c] = D[r] * J[r, c]
        b[r] = Km_T[r] * v_prev[r] + wrench[r]
    if track:
        rho = np.empty(6)
        for r in range(3):
            rho[r] = p_d[r] - p[r]
        rho[3:] = _orientation_error(q_d, R)
        for r in range(6):
            b[r] += K_m[r] * a_d[r] + K_d[r] * v_d[r] + K_p[r] * rho[r]


@numba.njit(cache=True)
def _orientation_error(q_d, R):
    """vec(o_d ∗ o⁻¹), the short way round (see :func:`orientation_error`)."""
    t = R[0, 0] + R[1, 1] + R[2, 2]
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        w, x, y, z = (
            0.25 * s,
            (R[2, 1] - R[1, 2]) / s,
            (R[0, 2] - R[2, 0]) / s,
            (R[1, 0] - R[0, 1]) / s,
        )
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        w, x, y, z = (
            (R[2, 1] - R[1, 2]) / s,
            0.25 * s,
            (R[0, 1] + R[1, 0]) / s,
            (R[0, 2] + R[2, 0]) / s,
        )
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        w, x, y, z = (
            (R[0, 2] - R[2, 0]) / s,
            (R[0, 1] + R[1, 0]) / s,
            0.25 * s,
            (R[1, 2] + R[2, 1]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        w, x, y, z = (
            (R[1, 0] - R[0, 1]) / s,
            (R[0, 2] + R[2, 0]) / s,
            (R[1, 2] + R[2, 1]) / s,
            0.25 * s,
        )
    # e = q_d ∗ conj(o)
    aw, ax, ay, az = q_d[0], q_d[1], q_d[2], q_d[3]
    ew = aw * w + ax * x + ay * y + az * z
    ex = -aw * x + ax * w - ay * z + az * y
    ey = -aw * y + ax * z + ay * w - az * x
    ez = -aw * z - ax * y + ay * x + az * w
    out = np.empty(3)
    sign = 1.0 if ew >= 0 else -1.0
    out[0], out[1], out[2] = sign * ex, sign * ey, sign * ez
    return out


class HandGuiding(Admittance):
    """Hand-guiding (Eq. 30): the admittance with K_p = 0 and no reference motion, so the tool
    moves only as the measured wrench pushes it."""

    name = "hand_guiding"
    track_reference = False


class Posture(Task):
    """Preferred joint configuration (Eqs. 31–32) on the 16 torso and arm joints, plus a
    still base: rows q̇ = q̇_d + K_jc (q_d − q) for the 16 joints and (v, ω) = 0 for the base.

    The paper's K_jc has no base entries; a tracked base should not creep while the arms work,
    so at this lowest priority the base rows weigh ``base_weight`` times a joint row and the
    base moves only when a higher level needs it. With ``base_yaw`` (the parked heading, rad)
    the ω row is ω = ``base_yaw_gain`` · (base_yaw − θ) (angle wrapped to ±π) instead: once a
    higher level has turned the base (carrying a bunch to the box, the whole body turns base
    and torso against each other), it turns back and the torso and arms follow, so the next
    bunch starts from the parked pose. The target comes from ``inputs.posture``/
    ``posture_rate`` when given, else from the fixed ``q_desired`` (16) with zero rate.
    """

    name = "posture"

    def __init__(
        self,
        gain,
        q_desired,
        base_weight: float = 1e6,
        base_yaw: float | None = None,
        base_yaw_gain: float = 0.0,
    ):
        self.gain = np.asarray(gain, float)
        self.q_desired = np.asarray(q_desired, float)
        self.base_yaw = None if base_yaw is None else float(base_yaw)
        self.base_yaw_gain = float(base_yaw_gain)
        self._weight = np.r_[base_weight, base_weight, np.ones(16)]
        self._weight.setflags(write=False)
        if self.gain.shape != (16,) or self.q_desired.shape != (16,):
            raise ValueError(
                f"posture: expected 16 gains and 16 target positions, got {self.gain.shape} "
                f"and {self.q_desired.shape}"
            )
        self._A = np.eye(NUM_COMMANDED)
        self._A.setflags(write=False)  # constant rows: the solver caches their box structure

    def rows(self, state, inputs):
        q_d = self.q_desired if inputs.posture is None else inputs.posture
        b = np.zeros(NUM_COMMANDED)
        b[2:] = self.gain * (q_d - state.q[3:])
        if self.base_yaw is not None:
            b[1] = self.base_yaw_gain * math.remainder(self.base_yaw - state.q[2], 2 * math.pi)
        if inputs.posture_rate is not None:
            b[2:] += inputs.posture_rate
        return Rows(self._A, b, b, weight=self._weight)
