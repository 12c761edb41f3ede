"""The operational tasks: end-effector admittance (Eqs. 23–29) and hand-guiding (Eq. 30).

Signs (derived from intent; the paper's γ and right-hand side −γ − h of Eqs. 27–28 are slips:
with them a push would move the tool *against* the push). h_ext is the wrench applied *to*
the tool by the environment or the operator, [f; τ] in W at the TCP (the compensated F/T
reading, see :mod:`canopies_drake.station.wrist_ft`). The desired behaviour is that of a
mass–spring–damper pushed by h_ext: K_m (a − a_d) + K_d (v − v_d) + K_p (x − x_d) = h_ext,
i.e. K_m ã + K_d ṽ + K_p ρ̃ = −h_ext with the paper's error signs (ã = a_d − a, ...). With
a ≈ (v − v_prev)/T:

    (K_m/T + K_d) J q̇ = K_m a_d + (K_m/T) v_prev + K_d v_d + K_p ρ̃ + h_ext,

ρ̃ = [p_d − p; vec(o_d ∗ o⁻¹)] with the quaternion product's scalar part >= 0. Each side's six
rows are divided by its translational D_t = K_m/T + K_d (2253 with Table 2's gains): the
translational rows then read in m/s and the rotational ones keep their D_r/D_t scale, so their
relative weights are Eq. (29)'s, while the solver's damping δ I of Eq. (10) keeps its meaning
next to them. Unscaled, δ = 1e-6 was 2e-13 of the rows' own scale D_t², below what double
precision resolves: the min-norm choice in the tools' null space was left to round-off, and a
warm-started solve returned joints creeping there at 5-60 mrad/s with both tools still.

Hand-guiding is the admittance with K_p = 0, a_d = v_d = 0:
(K_m/T + K_d) J q̇ = (K_m/T) v_prev + h_ext. One task serves both:
:meth:`Admittance.set_guided` switches a side between tracking its reference with the
autonomous gains and hand-guiding with the guided ones (Section 5.2).

Singularity damping (not in the paper). Eq. (30) as exact rows asks for unbounded joint rates
where J loses rank (the operator drags the elbow straight or folds the arm against a wall):
only the velocity limits bound them, and the level then flips between saturated solutions
every tick. So a guided side's arm joints get a joint-velocity cost in the level's Q_i of
Eq. (10): ``Q_i += 2 λ² I`` on its seven arm columns. With the (scaled) rows' unit slack
weight the level then minimises ``|J_t q̇ − b_t/D_t|² + λ² |q̇_arm|² + ...``: damped least
squares on that arm, a
relative error λ²/σ² along a direction of J whose singular value σ is well above λ, bounded
rates along one below it (λ D_t/D_r in the rotational rows). The cost binds no level below
(only a level's slack is fixed, Eq. 10), the arm's null space stays free for the posture task,
and the rows keep the same weight as the other side's: a guided tool does not give way when
the other arm's tracking moves the torso or the base. A tracking side is exact (the paper's
rows), except close to a singularity of its arm: its stiffness holds the tool near a reachable
reference, but while the other tool is guided the body moves under it, and holding the tool
still in W can stretch the arm to its elbow singularity (joint 4 at 0), where exact rows ask
for rates that grow as 1/σ. So a tracking side is damped with the variable λ √(1 − (σ/ε)²)
while σ, the smallest singular value of its arm's 6 x 7 Jacobian (rows [v; ω], the seven arm
columns), is below ε (``singularity_threshold``), the singularity-robust damping of
Chiaverini (1997); above ε, and with ε = 0, its rows stay exact.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from canopies_drake.hqp.rows import Rows, Task
from canopies_drake.joint_order import NUM_COMMANDED, SIDES, arm_slice
from canopies_drake.spatial import orientation_error_nb

_IDENTITY_QUATERNION = np.array([1.0, 0.0, 0.0, 0.0])


class Admittance(Task):
    """End-effector admittance (Eqs. 23–29, signs in the module docstring): 6 equality rows per
    side.

    ``gains`` maps each side to its tracking (autonomous) (K_m, K_d, K_p) as 6-vectors
    (diagonals, [translational x3, rotational x3]) and ``guided_gains`` to its hand-guiding
    ones (K_p is ignored: hand-guiding has none; default: ``gains``); ``period`` is the control
    period T [s]; ``frames`` the end-effector frame of each side. :meth:`set_guided` switches a
    side between tracking and hand-guiding, the operational task switch of the high-level
    layer; :class:`HandGuiding` starts with every side guided. ``singularity_damping`` is λ of
    the damped least squares on the guided sides, and the largest λ of the tracked sides near a
    singularity of their arm, below the smallest singular value ``singularity_threshold`` of
    the arm's Jacobian (module docstring; 0: exact rows).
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
        guided_gains=None,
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
        guided_gains = guided_gains or gains
        self._mode_gains = {
            s: {False: _diagonals(gains[s]), True: _diagonals(guided_gains[s])} for s in self.sides
        }
        self.tracking = {s: self.track_reference for s in self.sides}
        self._update_derived()

    @property
    def gains(self) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Each side's (K_m, K_d, K_p) in its current mode."""
        return {s: self._mode_gains[s][not self.tracking[s]] for s in self.sides}

    def set_guided(self, side: str, guided: bool) -> None:
        """Hand-guiding (True) or tracking the reference (False) for ``side``; a no-op when
        nothing changes (the controller calls it every tick)."""
        if side not in self.tracking or self.tracking[side] != bool(guided):
            return
        self.tracking[side] = not guided
        self._update_derived()

    def _update_derived(self) -> None:
        gains = self.gains
        # (K_m / T + K_d) and K_m / T per side, reused every tick.
        self._D = {s: m / self.period + d for s, (m, d, _) in gains.items()}
        self._Km_T = {s: m / self.period for s, (m, _, _) in gains.items()}
        lam = self.singularity_damping
        self._cost = None
        damped = [s for s in self.sides if lam > 0.0 and not self.tracking[s]]
        if damped:
            self._cost = np.zeros(NUM_COMMANDED)
            for s in damped:
                self._cost[arm_slice(s)] = self._arm_cost(s, lam)
            self._cost.setflags(write=False)
        self._watched = [
            s
            for s in self.sides
            if self.tracking[s] and lam > 0.0 and self.singularity_threshold > 0.0
        ]

    def _arm_cost(self, side: str, lam: float) -> float:
        """The Q_i entry of damped least squares with λ = ``lam`` on ``side``'s arm joints."""
        return 2.0 * lam**2

    def _costs(self, state):
        """This tick's joint-velocity cost: the guided sides', plus any tracked side whose arm
        is within ``singularity_threshold`` of a singularity, damped by its variable λ."""
        cost = self._cost
        eps, lam = self.singularity_threshold, self.singularity_damping
        for side in self._watched:
            arm = arm_slice(side)
            sigma = _smallest_singular_value_below(state.frames[self.frames[side]].J_W[:, arm], eps)
            if sigma < eps:
                cost = np.zeros(NUM_COMMANDED) if cost is None else cost.copy()
                cost[arm] = self._arm_cost(side, lam * math.sqrt(1.0 - (sigma / eps) ** 2))
        return cost

    def rows(self, state, inputs):
        n = len(self.sides)
        A, b = np.empty((6 * n, NUM_COMMANDED)), np.empty(6 * n)
        zero = np.zeros(6)
        gains = self.gains
        for k, side in enumerate(self.sides):
            K_m, K_d, K_p = gains[side]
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
            A[6 * k : 6 * k + 6] /= self._D[side][0]  # m/s in the translational rows
            b[6 * k : 6 * k + 6] /= self._D[side][0]
        return Rows(A, b, b, cost=self._costs(state))


def _diagonals(gains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return tuple(np.asarray(g, float) for g in gains)


class HandGuiding(Admittance):
    """Hand-guiding (Eq. 30): the admittance with K_p = 0 and no reference motion, so the tool
    moves only as the measured wrench pushes it; every side starts guided."""

    name = "hand_guiding"
    track_reference = False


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
        rho[3:] = orientation_error_nb(q_d, R)
        for r in range(6):
            b[r] += K_m[r] * a_d[r] + K_d[r] * v_d[r] + K_p[r] * rho[r]
