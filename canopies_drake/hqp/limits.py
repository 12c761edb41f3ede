"""Limits on the command itself: joint position, velocity and rate limits, and the hand-guided
tools' speed cap.

* :class:`JointLimits` (Eqs. 12–15 of the paper, plus a rate limit and a braking bound the
  paper does not have) merges into one box row per commanded velocity:
  ``max(q̇_min, −b(q − q_min), q̇_prev − a T) <= q̇ <= min(q̇_max, b(q_max − q), q̇_prev + a T)``
  with ``b(h) = min(φ h, β(h))`` for h >= 0 (``φ h`` below 0).
  The rate window ``q̇_prev ± a T`` (``a`` the joint's acceleration limit, ``T`` the control
  period) keeps every command within reach of the last one, from any start state: a start
  inside a safety threshold, a joint past its limit, a recovery after a protective stop. With
  ``a >= φ q̇_max`` the joint-limit CBF's own braking (q̇ <= φ h shrinks by at most φ T q̇ a
  tick) always fits in the window; with a smaller ``a`` (the arm's wrists cannot follow more
  than ~10 rad/s²) it does not at speed, so the bound also holds the speed at which the joint
  can still stop within h at the rate limit: stopping from ``q̇ = n a T`` takes n ticks and
  ``a T² n (n + 1) / 2`` of travel, so ``β(h) = sqrt((a T / 2)² + 2 a h) − a T / 2``, a CBF too
  (zero at the limit, positive inside). The servos lag their command (~30 ms for the heavy torso
  lift), so the bounds are computed at the position the joint will have reached by then,
  ``q + lag q̇_prev``: a joint braking toward its limit starts braking that much earlier (the
  reported h is the measured one). When a joint is so far past a limit that the CBF asks for
  more than the velocity limit, the CBF's bound becomes that limit (the fastest admissible
  recovery). When the rate window and the CBF's interval do not meet (a joint pushed toward
  its limit faster than the controller commanded, or a start past a limit), the command is
  the window's edge nearest the interval, as close to it as the rate allows, except that it
  never carries the joint past its limit within one tick (q + T q̇ stays inside) nor further
  out once it is past: both bounds become that value, so the bounds never cross.
* :class:`ToolSpeedLimit` (not in the paper) caps a hand-guided tool's commanded linear speed
  at ISO 10218-1's 0.25 m/s for hand guiding: rows ``|d_iᵀ J_p q̇| <= c`` for 13 directions d_i
  (a cube's 3 face normals, 6 edge and 4 corner directions). Those 26 half-spaces bound a
  polytope whose farthest vertex is 1.128 c from the origin, so ``c = v_max / 1.128`` keeps
  ``‖J_p q̇‖ <= v_max`` exactly; the cap then lies between 0.886 v_max and v_max depending on
  the direction. Rows of a tool that is not guided have infinite bounds. The measured speed is
  the chord over a tick, ``‖p(q + T q̇) − p(q)‖ / T``, which is ``J_p q̇`` at the tick's
  midpoint to second order, not at its start: where the Jacobian turns within the tick (the
  base turning, a wrist near a singularity) ``J_p(q) q̇`` undershot the chord by up to 8 %.
  With ``inputs.midpoint``, the state at ``q + T/2 q̇_prev`` (the controller supplies it while a
  tool is guided), each side's bound shrinks by ``r = min(1, ‖J_p q̇_prev‖ / ‖J_p,mid q̇_prev‖)``,
  so a command along the last one meets the cap over the whole tick. The rows keep ``J_p(q)``:
  rows at the midpoint Jacobian, next to the admittance's rows at ``J(q)``, are nearly but not
  exactly parallel, and that sliver made the levels below falsely infeasible.
"""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np

from canopies_drake.hqp.rows import COMMAND_TO_MEASURED, Rows, Task
from canopies_drake.joint_order import NUM_COMMANDED, SIDES


class JointLimits(Task):
    """Joint position limits as CBFs (Eqs. 12–14) merged with velocity limits (Eq. 15) and a
    rate limit (module docstring).

    ``position_lower/upper`` are in the measured layout's units per commanded joint (the base v
    entry is ignored: the base has no position limit along its heading); ``velocity_lower/
    upper`` are the 18 command limits; ``acceleration`` the 18 rate limits (rad/s², m/s²;
    ``inf`` disables them), ``period`` the control period T [s] and ``lag`` the servos' tracking
    lag [s] (module docstring).
    """

    name = "joint_limits"
    has_barrier = True

    def __init__(
        self,
        position_lower,
        position_upper,
        velocity_lower,
        velocity_upper,
        gain,
        acceleration=math.inf,
        period: float = 0.01,
        lag: float = 0.0,
    ):
        self.q_lo = np.asarray(position_lower, float)
        self.q_hi = np.asarray(position_upper, float)
        self.v_lo = np.asarray(velocity_lower, float)
        self.v_hi = np.asarray(velocity_upper, float)
        self.gain = gain
        self.period = float(period)
        self.rate_step = np.broadcast_to(np.asarray(acceleration, float) * period, (NUM_COMMANDED,))
        if not (
            np.all(self.q_lo <= self.q_hi) and np.all(self.v_lo <= 0) and np.all(self.v_hi >= 0)
        ):
            raise ValueError("joint limits: expected lower <= upper and velocity limits around 0")
        if not (np.all(self.rate_step >= 0) and period > 0 and 0 <= lag < math.inf):
            raise ValueError(
                "joint limits: expected acceleration limits >= 0, a period > 0 and a lag >= 0"
            )
        self.lag = float(lag)
        self.rate_step = np.ascontiguousarray(self.rate_step)
        self._A = np.eye(NUM_COMMANDED)
        self._A.setflags(write=False)  # constant identity rows: the solver's cached box path
        self._zeros = np.zeros(NUM_COMMANDED)

    def rows(self, state, inputs):
        lower, upper, h = np.empty(NUM_COMMANDED), np.empty(NUM_COMMANDED), np.empty(NUM_COMMANDED)
        previous = inputs.previous_qdot
        _joint_limit_rows(
            state.q,
            COMMAND_TO_MEASURED,
            self.q_lo,
            self.q_hi,
            self.v_lo,
            self.v_hi,
            self.gain,
            self._zeros if previous is None else previous,
            self.rate_step,
            self.period,
            self.lag,
            lower,
            upper,
            h,
        )
        return Rows(self._A, lower, upper, h, self._zeros)


@numba.njit(cache=True)
def _joint_limit_rows(
    q, to_measured, q_lo, q_hi, v_lo, v_hi, gain, prev, step, period, lag, lower, upper, h
):
    for j in range(len(lower)):
        lo, hi, hj = v_lo[j], v_hi[j], math.inf
        h_lo = h_hi = math.inf
        if to_measured[j] >= 0:
            qj = q[to_measured[j]]
            hj = min(qj - q_lo[j], q_hi[j] - qj)
            qj += lag * prev[j]  # where the lagging servo will have taken it
            h_lo, h_hi = qj - q_lo[j], q_hi[j] - qj
            lo = max(lo, -_braking_bound(gain, h_lo, step[j], period))
            hi = min(hi, _braking_bound(gain, h_hi, step[j], period))
        # Past a limit by more than one CBF step can undo at the velocity limit: recover at
        # the velocity limit.
        lo = min(lo, v_hi[j])
        hi = max(hi, v_lo[j], lo)
        # The rate window; where it misses [lo, hi], its nearest edge, kept from carrying the
        # joint past its limit within a tick or further out once past (module docstring).
        r_lo, r_hi = prev[j] - step[j], prev[j] + step[j]
        if hi < r_lo:
            x = r_lo
            if to_measured[j] >= 0:
                x = min(x, max(h_hi / period, 0.0))
            lo = hi = min(max(x, v_lo[j]), v_hi[j])
        elif lo > r_hi:
            x = r_hi
            if to_measured[j] >= 0:
                x = max(x, min(-h_lo / period, 0.0))
            lo = hi = min(max(x, v_lo[j]), v_hi[j])
        else:
            lo, hi = max(lo, r_lo), min(hi, r_hi)
        lower[j], upper[j], h[j] = lo, hi, hj


@numba.njit(cache=True)
def _braking_bound(gain, h, step, period):
    """The largest speed toward a limit h away: the CBF's φ h, and for h >= 0 no more than the
    joint can shed at ``step`` per tick before reaching it (module docstring)."""
    if h <= 0.0 or not math.isfinite(step):
        return gain * h
    return min(gain * h, math.sqrt(0.25 * step * step + 2.0 * step / period * h) - 0.5 * step)


def _speed_directions() -> tuple[np.ndarray, float]:
    """The 13 unit directions of :class:`ToolSpeedLimit` and the circumradius of the polytope
    ``|d_iᵀ v| <= 1`` (its farthest vertex from the origin)."""
    raw = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    raw += [(1, s, 0) for s in (1, -1)] + [(1, 0, s) for s in (1, -1)]
    raw += [(0, 1, s) for s in (1, -1)]
    raw += [(1, a, b) for a in (1, -1) for b in (1, -1)]
    d = np.array(raw, float)
    d /= np.linalg.norm(d, axis=1)[:, None]
    planes = np.vstack([d, -d])
    radius = 0.0
    for rows in itertools.combinations(range(len(planes)), 3):
        M = planes[list(rows)]
        if abs(np.linalg.det(M)) < 1e-9:
            continue
        vertex = np.linalg.solve(M, np.ones(3))
        if np.all(planes @ vertex <= 1 + 1e-9):
            radius = max(radius, float(np.linalg.norm(vertex)))
    d.setflags(write=False)
    return d, radius


_DIRECTIONS, _CIRCUMRADIUS = _speed_directions()


class ToolSpeedLimit(Task):
    """A hand-guided tool's commanded TCP speed ``‖J_p q̇‖ <= max_speed`` [m/s] (module
    docstring): 13 two-sided rows per side, with infinite bounds while the side is not guided.
    ``frames`` maps each side to its tool frame (default ``{side}_tcp``)."""

    name = "tool_speed_limit"

    def __init__(self, sides, max_speed: float, frames=None):
        if not 0 < max_speed < math.inf:
            raise ValueError(f"tool speed limit: expected 0 < max_speed < inf m/s, got {max_speed}")
        self.sides = tuple(sides)
        for s in self.sides:
            if s not in SIDES:
                raise ValueError(f"tool speed limit: unknown side {s!r}, expected one of {SIDES}")
        self.max_speed = float(max_speed)
        self.row_bound = self.max_speed / _CIRCUMRADIUS
        self.frames = frames or {s: f"{s}_tcp" for s in self.sides}
        self.guided = {s: False for s in self.sides}
        self._bounds: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._idle: Rows | None = None

    @property
    def active(self) -> bool:
        """Whether any of its tools is guided (its rows bind)."""
        return any(self.guided.values())

    def set_guided(self, side: str, guided: bool) -> None:
        if side in self.guided:
            self.guided[side] = bool(guided)

    def _bounds_for(self, key: tuple) -> tuple[np.ndarray, np.ndarray]:
        """Read-only (lower, upper) for one pattern of guided sides, built once."""
        if key not in self._bounds:
            k = len(_DIRECTIONS)
            upper = np.concatenate([np.full(k, self.row_bound if g else np.inf) for g in key])
            lower = -upper
            upper.setflags(write=False)
            lower.setflags(write=False)
            self._bounds[key] = (lower, upper)
        return self._bounds[key]

    def _chord_ratio(self, side: str, J_p: np.ndarray, inputs) -> float:
        """``r`` of the module docstring: 1 without a midpoint or a previous motion."""
        if inputs.midpoint is None or inputs.previous_qdot is None:
            return 1.0
        J_mid = inputs.midpoint.frames[self.frames[side]].J_W[:3]
        start = float(np.linalg.norm(J_p @ inputs.previous_qdot))
        middle = float(np.linalg.norm(J_mid @ inputs.previous_qdot))
        return min(1.0, start / middle) if middle > 1e-9 else 1.0

    def _idle_rows(self) -> Rows:
        """The rows while nobody guides: every bound infinite, so the cascade skips the level
        (``Level.unbounded``) and A is never read; a constant zero A, built once."""
        if self._idle is None:
            A = np.zeros((len(_DIRECTIONS) * len(self.sides), NUM_COMMANDED))
            A.setflags(write=False)
            self._idle = Rows(A, *self._bounds_for(tuple(False for _ in self.sides)))
        return self._idle

    def rows(self, state, inputs):
        if not self.active:
            return self._idle_rows()
        k = len(_DIRECTIONS)
        A = np.empty((k * len(self.sides), NUM_COMMANDED))
        ratios = np.ones(len(self.sides))
        for i, side in enumerate(self.sides):
            J_p = state.frames[self.frames[side]].J_W[:3]
            np.matmul(_DIRECTIONS, J_p, out=A[k * i : k * i + k])
            if self.guided[side]:
                ratios[i] = self._chord_ratio(side, J_p, inputs)
        lower, upper = self._bounds_for(tuple(self.guided[s] for s in self.sides))
        if np.all(ratios == 1.0):
            return Rows(A, lower, upper)
        scale = np.repeat(ratios, k)
        return Rows(A, lower * scale, upper * scale)
