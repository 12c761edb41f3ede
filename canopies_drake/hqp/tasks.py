"""The task library of the low-level layer (Section 5.1): each task returns its QP rows.

A task turns a :class:`~canopies_drake.kinematics.KinematicState` (and, for operational tasks,
the references in :class:`TaskInputs`) into rows ``lower <= A q̇ <= upper`` over the 18
commanded velocities (:mod:`canopies_drake.hqp.rows`). Tasks know nothing of solvers; the
cascade only stacks rows. This module holds the safety distances and the posture, and gathers
the whole library: the limits are in :mod:`~canopies_drake.hqp.limits`, the admittance and
hand-guiding in :mod:`~canopies_drake.hqp.admittance` (each with its derivation).

Conventions, derived from each task's stated intent (the paper's printed signs differ in places):

* CBF rows. A safety task keeps h(q) >= 0 with ḣ >= −φ h (Eq. 6 with α(h) = h). For a task
  value σ with Jacobian J = ∂σ/∂q and a minimum σ_min, h = σ − σ_min and the row is
  J q̇ >= −φ (σ − σ_min); for a maximum, h = σ_max − σ and −J q̇ >= −φ (σ_max − σ).
  The paper's self-collision CBF h = σ_min − σ and Jacobians −n̂ᵀJ are sign slips: with
  those, the robot would be pushed *into* collision. In discrete time (period T) the row keeps
  h >= 0 exactly for linear σ when φ T <= 1 and approximately otherwise. On the robot the
  servos trail their command by ``lag`` (~30 ms), so the distance rows are enforced at the
  state they will have reached, ``h + lag J q̇_prev`` (:func:`_barrier_bound`).
* Distances: virtual wall σ = n̂ᵀ(p_j − p¹), J = n̂ᵀ J_p (Eq. 16, sign fixed); point–point
  σ = ‖p_j − p_l‖, J = n̂ᵀ (J_j − J_l) with n̂ = (p_j − p_l)/σ (Eq. 19, sign fixed); point–segment
  and point–box use the closest point of the segment or box surface as p_l, whose Jacobian is
  that of the obstacle point coinciding with it (exact for the distance's gradient).
* Admittance and hand-guiding (Eqs. 23–30): a push moves the tool the way it is pushed; the
  paper's γ has slipped signs (:mod:`canopies_drake.hqp.admittance`).
* Joint limits (Eqs. 12–15) merge into one box row per joint, with a rate limit
  (:mod:`canopies_drake.hqp.limits`).
* Posture (Eqs. 31–32): q̇ = q̇_d + K_jc (q_d − q) on the torso and arm joints (16 columns).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from canopies_drake.hqp.admittance import Admittance, HandGuiding
from canopies_drake.hqp.limits import JointLimits, ToolSpeedLimit
from canopies_drake.hqp.rows import (
    COMMAND_TO_MEASURED,
    EndEffectorReference,
    Rows,
    Task,
    TaskInputs,
)
from canopies_drake.joint_order import NUM_COMMANDED
from canopies_drake.spatial import skew_batch

__all__ = [
    "COMMAND_TO_MEASURED",
    "Admittance",
    "EndEffectorReference",
    "HandGuiding",
    "JointLimits",
    "Posture",
    "Rows",
    "SelfCollisions",
    "Task",
    "TaskInputs",
    "ToolSpeedLimit",
    "VirtualWalls",
]


def _barrier_bound(
    gain: float, h: np.ndarray, lag: float, A: np.ndarray, inputs, drift=None
) -> np.ndarray:
    """The CBF rows' lower bound ``−φ h``, with h where the servos will have taken it.

    The servos lag their command by about ``lag`` (they track an integrated velocity through a
    PD), so a row evaluated at the measured state acts on a state that has already moved on by
    ``lag A q̇_prev``: approaching a threshold, the robot overshoots it by about that much. The
    bound uses ``h + lag A q̇_prev`` instead, which brakes that much earlier; the reported h
    stays the measured one. ``lag`` = 0 (or no previous command) gives Eq. (6) as written.

    ``drift`` is ḣ from motion the controller does not command (the head's pan and tilt): the
    CBF condition on the total rate, A q̇ + drift >= −φ h, bounds A q̇ by −φ h − drift, with
    the drift in the lag-ahead h too.

    The distance tasks pass ``h − margin`` (``controller.cbf_margin``): the servos do not follow
    a command exactly (they catch up on the integral of past commands), and along a distance
    row their measured rate ran up to ~5 mm/s below the commanded one while a CBF was active in
    field runs, which took h 1-1.3 mm below its threshold; enforcing the rows that much inside
    the threshold keeps the real distance outside it. The reported h is the true one.
    """
    previous = inputs.previous_qdot
    ahead = h if lag == 0.0 or previous is None else h + lag * (A @ previous)
    if drift is None:
        return -gain * ahead
    return -gain * (ahead + lag * drift) - drift


class VirtualWalls(Task):
    """Virtual walls (Eqs. 16–18): each listed point stays ``min_distance`` on the normal side
    of a plane fixed in a robot frame (e.g. over the base), so the base's own motion does not
    count. ``walls`` is a list of (frame name, three plane points in that frame, point names);
    ``lag`` [s] enforces the rows ahead of the servos' lag, ``margin`` [m] that much inside
    the threshold (:func:`_barrier_bound`)."""

    name = "virtual_walls"
    has_barrier = True

    def __init__(
        self,
        walls,
        point_names,
        min_distance: float,
        gain: float,
        lag: float = 0.0,
        margin: float = 0.0,
    ):
        self.gain, self.min_distance, self.lag, self.margin = gain, min_distance, lag, margin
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
        lower = _barrier_bound(self.gain, h - self.margin, self.lag, A, inputs)
        return Rows(A, lower, self._inf, h, self._mins)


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
    surface. ``obstacles`` are :class:`~canopies_drake.robot_config.ObstacleConfig`; ``pairs`` is
    a list of (obstacle name, point names, minimum distance). All rows are computed at once: a
    point obstacle is a segment whose ends coincide. ``lag`` [s] enforces the rows ahead of the
    servos' lag, ``margin`` [m] that much inside the threshold (:func:`_barrier_bound`).

    The head moves on its own (the FSM aims it, and turns it against the torso while the head
    camera detects): with ``inputs.head_rate`` the rows' bound includes the rate at which the head's
    motion changes each distance, n·(J_head,i − (1 − t) J_head,a − t J_head,b) η̇, so an arm
    gives way to an approaching head instead of letting it close in by (its speed)/φ. Measured
    in field runs before: self-collision margins of −1 to −1.5 mm, head to wrist, in 2 of 3."""

    name = "self_collisions"
    has_barrier = True

    def __init__(
        self, obstacles, pairs, point_names, gain: float, lag: float = 0.0, margin: float = 0.0
    ):
        self.gain, self.lag, self.margin = gain, lag, margin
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
        drift = None
        if inputs.head_rate is not None and state.J_head is not None:
            B = np.empty((m, 2))
            _segment_distance_rows(P, state.J_head, self._i, self._a, self._b, B, np.empty(m))
            drift = B @ inputs.head_rate
        if self._boxes:
            A, dist = [A], [dist]
            for frame, half, idx, _ in self._boxes:  # closest point of the box surface
                F = state.frames[frame]
                q = P[idx]
                closest = F.p_W + np.clip((q - F.p_W) @ F.R_W, -half, half) @ F.R_W.T
                # The box point at `closest` moves with F: J_v − [r]× J_ω.
                Jc = F.J_W[None, :3] - skew_batch(closest - F.p_W) @ F.J_W[3:]
                d = q - closest
                norm = np.sqrt((d * d).sum(1))
                nb = d / np.maximum(norm, 1e-9)[:, None]
                A.append((nb[:, None, :] @ (J[idx] - Jc))[:, 0])
                dist.append(norm)
            A, dist = np.vstack(A), np.concatenate(dist)
            if drift is not None:  # a box is fixed in a robot frame: no head drift
                drift = np.concatenate([drift, np.zeros(len(dist) - m)])
        h = dist - self._mins
        lower = _barrier_bound(self.gain, h - self.margin, self.lag, A, inputs, drift)
        return Rows(A, lower, self._inf, h, self._mins)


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
