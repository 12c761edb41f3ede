"""End-effector trajectories: waypoints joined by trapezoidal velocity profiles (Section 4.2).

The Trajectory Generation module of the paper (Fig. 2) feeds the admittance task (Section 5.1.4)
with the desired pose ρ_d = [p_d; o_d], velocity v_d = [ṗ_d; ω_d] and acceleration
a_d = [p̈_d; α_d] of each end effector. Here each pair of consecutive waypoints is joined
rest-to-rest by a :class:`PoseSegment`: the position moves along the straight line and the
orientation along the shortest great arc (slerp), both driven by one normalised trapezoidal
profile s(t) ∈ [0, 1], so they start and finish together.

Conventions: frames in W, SI units (m, rad, s), quaternions [w, x, y, z], spatial velocities
[v; ω] and accelerations [a; α], both in W.

No ``from __future__ import annotations`` here: :class:`MotionLimits` is meant to be loaded with
``pydrake.common.yaml.yaml_load_typed``, which needs real (not string) annotations.
"""

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from canopies_drake.spatial import quaternion_multiply

#: Distances (m) and angles (rad) below this are no motion: they set no duration.
_NEGLIGIBLE = 1e-12


@dataclass
class MotionLimits:
    """Cartesian limits of one end-effector motion (magnitudes along the path).

    ``linear_velocity`` [m/s], ``linear_acceleration`` [m/s²], ``angular_velocity`` [rad/s],
    ``angular_acceleration`` [rad/s²]; all must be finite and positive.
    """

    linear_velocity: float = 0.25
    linear_acceleration: float = 0.5
    angular_velocity: float = 0.8
    angular_acceleration: float = 1.6

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first field that is not a finite positive number."""
        for name in (
            "linear_velocity",
            "linear_acceleration",
            "angular_velocity",
            "angular_acceleration",
        ):
            _require_positive(f"MotionLimits.{name}", getattr(self, name))


@dataclass
class TrajectoryRequest:
    """A request for one arm: go through ``waypoints`` in order, each joined rest-to-rest.

    ``waypoints`` is a list of (p_WE (3,) [m], quaternion [w, x, y, z] (4,)) in W. A request
    whose ``request_id`` differs from the one being executed starts a new trajectory; id 0
    means "no request". ``limits`` None uses the executing system's default limits.
    ``from_measured`` starts from the measured pose instead of the current desired one: after
    hand-guiding the tool is wherever the operator left it, and the reference must start there.
    """

    request_id: int = 0
    waypoints: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    limits: MotionLimits | None = None
    from_measured: bool = False


def _require_positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    return value


def _as_position(name: str, p) -> np.ndarray:
    p = np.array(p, dtype=float)  # a copy: trajectories own their arrays
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be 3 finite numbers [m], got {p!r}")
    return p


def _as_unit_quaternion(name: str, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be 4 finite numbers [w, x, y, z], got {q!r}")
    norm = np.linalg.norm(q)
    if norm < 1e-9:
        raise ValueError(f"{name} must be a nonzero quaternion [w, x, y, z], got {q!r}")
    return q / norm


class TrapezoidalProfile:
    """Time-optimal rest-to-rest motion over ``distance`` with |ṡ| <= v_max, |s̈| <= a_max.

    Accelerate at a_max, cruise at v_max, decelerate at a_max. With the ramp time
    t_a = v_max / a_max the duration is T = distance / v_max + v_max / a_max when
    distance >= v_max² / a_max (trapezoid); for shorter distances the cruise vanishes and the
    profile is a triangle with peak velocity √(distance · a_max) and T = 2 √(distance / a_max).
    s, ṡ, s̈ are in the units of ``distance`` (m or rad, or 1 for a normalised profile) per s,
    s². s is C¹ (position and velocity continuous), s̈ is piecewise constant.
    """

    def __init__(self, distance: float, v_max: float, a_max: float):
        try:
            distance = float(distance)
        except (TypeError, ValueError):
            raise ValueError(f"distance must be a finite number >= 0, got {distance!r}") from None
        if not (math.isfinite(distance) and distance >= 0.0):
            raise ValueError(f"distance must be a finite number >= 0, got {distance!r}")
        self.distance = distance
        self.v_max = _require_positive("v_max", v_max)
        self.a_max = _require_positive("a_max", a_max)
        if distance * self.a_max >= self.v_max**2:
            self.peak_velocity = self.v_max
            self.ramp_time = self.v_max / self.a_max
            self.duration = distance / self.v_max + self.ramp_time
        else:
            self.peak_velocity = math.sqrt(distance * self.a_max)
            self.ramp_time = math.sqrt(distance / self.a_max)
            self.duration = 2.0 * self.ramp_time

    @property
    def is_triangular(self) -> bool:
        """True when the profile never reaches v_max (no cruise phase)."""
        return self.peak_velocity < self.v_max

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(s, ṡ, s̈) at time t [s] from the start; at rest at 0 before and at ``distance`` after."""
        T, ta, a, v = self.duration, self.ramp_time, self.a_max, self.peak_velocity
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= T:
            return self.distance, 0.0, 0.0
        if t < ta:
            return 0.5 * a * t * t, a * t, a
        if t <= T - ta:
            return 0.5 * a * ta * ta + v * (t - ta), v, 0.0
        r = T - t
        return self.distance - 0.5 * a * r * r, a * r, -a


class PoseSegment:
    """Rest-to-rest motion from (start_p, start_quat) to (goal_p, goal_quat), in W.

    With Δp = goal_p − start_p, the relative rotation q_Δ = goal ∗ start⁻¹ taken with w >= 0
    (the short way round: goal and −goal give the same motion), q_Δ = [cos(Θ/2), sin(Θ/2) u]
    with Θ ∈ [0, π] and axis u in W, and one normalised profile s(t) ∈ [0, 1]:

        p(t) = start_p + s Δp,                 v = ṡ Δp,     a = s̈ Δp
        q(t) = [cos(sΘ/2), sin(sΘ/2) u] ∗ start_quat,   ω = ṡ Θ u,   α = s̈ Θ u

    s(t) is the time-optimal trapezoid of :class:`TrapezoidalProfile` over distance 1 with
    ṡ <= min(v_max / |Δp|, ω_max / Θ) and s̈ <= min(a_max / |Δp|, α_max / Θ), so both motions
    respect their limits and finish together. Its duration is the longer of the translational
    (|Δp| at v_max, a_max) and rotational (Θ at ω_max, α_max) trapezoids whenever one shared
    profile of that duration exists, i.e. whenever one motion is the binding one for both the
    velocity and the acceleration limit; otherwise (one motion velocity-bound, the other
    acceleration-bound) no shared profile can be that short, and the duration is the shortest
    one that respects both, longer than either trapezoid.

    Times passed to :meth:`evaluate` are local, from the segment's start. The quaternion's sign
    is continuous from ``start_quat`` (at the end it is ±goal_quat, the same rotation).
    """

    def __init__(self, start_p, start_quat, goal_p, goal_quat, limits: MotionLimits | None = None):
        self.limits = MotionLimits() if limits is None else limits
        self.limits.validate()
        self.start_p = _as_position("start_p", start_p)
        self.start_quat = _as_unit_quaternion("start_quat", start_quat)
        goal_p = _as_position("goal_p", goal_p)
        goal_quat = _as_unit_quaternion("goal_quat", goal_quat)
        self.delta_p = goal_p - self.start_p
        self.distance = float(np.linalg.norm(self.delta_p))
        w, x, y, z = self.start_quat
        q_rel = quaternion_multiply(goal_quat, np.array([w, -x, -y, -z]))
        if q_rel[0] < 0.0:
            q_rel = -q_rel
        sin_half = float(np.linalg.norm(q_rel[1:]))
        self.angle = 2.0 * math.atan2(sin_half, float(q_rel[0]))
        if self.angle > _NEGLIGIBLE:
            self.axis = q_rel[1:] / sin_half
        else:
            self.angle, self.axis = 0.0, np.zeros(3)

        lim = self.limits
        v_n, a_n, durations = math.inf, math.inf, [0.0]
        if self.distance > _NEGLIGIBLE:
            v_n = min(v_n, lim.linear_velocity / self.distance)
            a_n = min(a_n, lim.linear_acceleration / self.distance)
            durations.append(
                TrapezoidalProfile(
                    self.distance, lim.linear_velocity, lim.linear_acceleration
                ).duration
            )
        if self.angle > 0.0:
            v_n = min(v_n, lim.angular_velocity / self.angle)
            a_n = min(a_n, lim.angular_acceleration / self.angle)
            durations.append(
                TrapezoidalProfile(
                    self.angle, lim.angular_velocity, lim.angular_acceleration
                ).duration
            )
        if math.isinf(v_n):
            self.profile = TrapezoidalProfile(0.0, 1.0, 1.0)
        else:
            self.profile = TrapezoidalProfile(1.0, v_n, a_n)
        #: The longer of the separate translational and rotational trapezoids' durations [s].
        self.separate_duration = max(durations)
        self.duration = self.profile.duration
        self.goal_p = goal_p
        self.goal_quat = self._orientation(1.0)

    def _orientation(self, s: float) -> np.ndarray:
        half = 0.5 * s * self.angle
        q = np.concatenate(([math.cos(half)], math.sin(half) * self.axis))
        q = quaternion_multiply(q, self.start_quat)
        return q / math.sqrt(q @ q)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p [m], quaternion [w, x, y, z], V = [v; ω] [m/s, rad/s], A = [a; α]) at local t [s].

        Before 0 it holds the start pose, after ``duration`` the goal pose, at rest.
        """
        if t >= self.duration:
            return self.goal_p.copy(), self.goal_quat.copy(), np.zeros(6), np.zeros(6)
        s, s_dot, s_ddot = self.profile.evaluate(t)
        p = self.start_p + s * self.delta_p
        rot = self.angle * self.axis
        V = np.concatenate((s_dot * self.delta_p, s_dot * rot))
        A = np.concatenate((s_ddot * self.delta_p, s_ddot * rot))
        return p, self._orientation(s), V, A


class PoseTrajectory:
    """Waypoints [(p, quat), ...] in W, each reached rest-to-rest from the previous one.

    Segment k is the :class:`PoseSegment` from waypoint k − 1 (the start pose for k = 0) to
    waypoint k; it starts at t0 + Σ_{j<k} T_j [s] (absolute time). Before t0 the trajectory
    holds the start pose, after :attr:`end_time` the last waypoint, at rest. With no waypoints
    it holds the start pose and is done from t0. Each segment starts at the previous one's end
    quaternion, so the quaternion's sign is continuous over the whole trajectory.
    """

    def __init__(
        self,
        start_p,
        start_quat,
        waypoints,
        limits: MotionLimits | None = None,
        t0: float = 0.0,
    ):
        self.limits = MotionLimits() if limits is None else limits
        self.t0 = float(t0)
        self.start_p = _as_position("start_p", start_p)
        self.start_quat = _as_unit_quaternion("start_quat", start_quat)
        self.segments: list[PoseSegment] = []
        self.start_times: list[float] = []
        p, q, t = self.start_p, self.start_quat, self.t0
        for i, waypoint in enumerate(waypoints):
            try:
                goal_p, goal_q = waypoint
            except (TypeError, ValueError):
                raise ValueError(
                    f"waypoint {i} must be a pair (p (3,), quaternion [w, x, y, z] (4,))"
                ) from None
            segment = PoseSegment(
                p,
                q,
                _as_position(f"waypoint {i} position", goal_p),
                _as_unit_quaternion(f"waypoint {i} quaternion", goal_q),
                self.limits,
            )
            self.segments.append(segment)
            self.start_times.append(t)
            p, q, t = segment.goal_p, segment.goal_quat, t + segment.duration
        self.end_time = t
        self.end_p, self.end_quat = p, q

    @property
    def duration(self) -> float:
        """Σ T_k [s]."""
        return self.end_time - self.t0

    def segment_index(self, t: float) -> int:
        """Index of the segment under way at absolute time t (0 before t0, the last after the
        end; −1 without waypoints)."""
        if not self.segments:
            return -1
        k = bisect.bisect_right(self.start_times, t) - 1
        return min(max(k, 0), len(self.segments) - 1)

    def done(self, t: float) -> bool:
        """True from :attr:`end_time` on."""
        return t >= self.end_time

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p, quaternion [w, x, y, z], V = [v; ω], A = [a; α]) in W at absolute time t [s]."""
        if not self.segments or t <= self.t0:
            return self.start_p.copy(), self.start_quat.copy(), np.zeros(6), np.zeros(6)
        k = self.segment_index(t)
        return self.segments[k].evaluate(t - self.start_times[k])
