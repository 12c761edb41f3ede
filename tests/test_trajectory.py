"""Trapezoidal profiles and pose trajectories: closed-form timing, limits respected, continuity,
derivatives consistent with finite differences, shortest-path slerp."""

import math

import numpy as np
import pytest

from canopies_drake.trajectory import (
    MotionLimits,
    PoseSegment,
    PoseTrajectory,
    TrapezoidalProfile,
)

H = 1e-6


def axis_angle_quaternion(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) * axis))


def quat_multiply(a, b):
    aw, av = a[0], np.asarray(a[1:])
    bw, bv = b[0], np.asarray(b[1:])
    return np.concatenate(([aw * bw - av @ bv], aw * bv + bw * av + np.cross(av, bv)))


def conj(q):
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotation_angle_between(q1, q2):
    """Angle [rad] of the rotation taking q2 to q1 (sign-insensitive)."""
    return 2 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def samples(profile, n=2001):
    t = np.linspace(-0.1, profile.duration + 0.1, n)
    return t, np.array([profile.evaluate(ti) for ti in t])


@pytest.mark.parametrize(
    "distance, v_max, a_max, expected",
    [
        (1.0, 0.25, 0.5, 1.0 / 0.25 + 0.25 / 0.5),  # trapezoid: d/v + v/a
        (0.05, 0.25, 0.5, 2 * math.sqrt(0.05 / 0.5)),  # triangle: 2 √(d/a)
        (0.125, 0.25, 0.5, 2 * 0.25 / 0.5),  # boundary d = v²/a: both give 2 v/a
    ],
)
def test_trapezoid_duration_matches_closed_form(distance, v_max, a_max, expected):
    profile = TrapezoidalProfile(distance, v_max, a_max)
    assert profile.duration == pytest.approx(expected, rel=1e-12)
    assert profile.is_triangular == (distance < v_max**2 / a_max)


@pytest.mark.parametrize("distance", [0.05, 0.125, 1.0, 3.0])
def test_trapezoid_respects_limits_and_is_continuous(distance):
    v_max, a_max = 0.25, 0.5
    profile = TrapezoidalProfile(distance, v_max, a_max)
    t, x = samples(profile)
    s, s_dot, s_ddot = x.T
    dt = t[1] - t[0]
    assert np.all(s_dot >= 0) and s_dot.max() <= v_max * (1 + 1e-12)
    assert np.abs(s_ddot).max() <= a_max * (1 + 1e-12)
    assert s[0] == 0.0 and profile.evaluate(profile.duration) == (distance, 0.0, 0.0)
    assert np.all(np.diff(s) >= 0)
    # Continuity: between samples s moves at most v_max dt and ṡ changes at most a_max dt.
    assert np.abs(np.diff(s)).max() <= v_max * dt * (1 + 1e-9)
    assert np.abs(np.diff(s_dot)).max() <= a_max * dt * (1 + 1e-9)
    # The peak is reached: v_max for a trapezoid, √(d a) for a triangle.
    assert s_dot.max() == pytest.approx(min(v_max, math.sqrt(distance * a_max)), rel=1e-2)


def near_switch(profile, t):
    """Whether t is within finite-difference reach of a jump of s̈."""
    return any(
        abs(t - tk) < 2 * H for tk in (profile.ramp_time, profile.duration - profile.ramp_time)
    )


def test_trapezoid_derivatives_match_finite_differences():
    profile = TrapezoidalProfile(0.8, 0.3, 0.7)
    for t in np.linspace(0.01, profile.duration - 0.01, 97):
        s_plus, v_plus, _ = profile.evaluate(t + H)
        s_minus, v_minus, _ = profile.evaluate(t - H)
        _, v, a = profile.evaluate(t)
        assert (s_plus - s_minus) / (2 * H) == pytest.approx(v, abs=1e-6)
        if not near_switch(profile, t):
            assert (v_plus - v_minus) / (2 * H) == pytest.approx(a, abs=1e-5)


def test_zero_distance_profile_has_zero_duration():
    profile = TrapezoidalProfile(0.0, 0.25, 0.5)
    assert profile.duration == 0.0
    assert profile.evaluate(0.0) == (0.0, 0.0, 0.0)
    assert profile.evaluate(1.0) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "args, word",
    [
        ((1.0, 0.0, 1.0), "v_max"),
        ((1.0, -1.0, 1.0), "v_max"),
        ((1.0, 1.0, 0.0), "a_max"),
        ((1.0, 1.0, math.nan), "a_max"),
        ((-1.0, 1.0, 1.0), "distance"),
        ((math.inf, 1.0, 1.0), "distance"),
    ],
)
def test_trapezoid_rejects_bad_inputs(args, word):
    with pytest.raises(ValueError, match=word):
        TrapezoidalProfile(*args)


def test_motion_limits_reject_non_positive_values():
    with pytest.raises(ValueError, match="angular_acceleration"):
        MotionLimits(angular_acceleration=0.0)
    with pytest.raises(ValueError, match="linear_velocity"):
        PoseSegment(np.zeros(3), [1, 0, 0, 0], np.ones(3), [1, 0, 0, 0], _unchecked_limits())


def _unchecked_limits():
    limits = MotionLimits()
    limits.linear_velocity = -1.0  # as a YAML load would set it, bypassing __post_init__
    return limits


Q0 = axis_angle_quaternion([0.3, -0.5, 0.8], 0.7)


def segment(dp, axis, angle, limits=None):
    p0 = np.array([0.4, -0.2, 1.1])
    q1 = quat_multiply(axis_angle_quaternion(axis, angle), Q0) if angle else Q0
    return PoseSegment(p0, Q0, p0 + np.asarray(dp, float), q1, limits or MotionLimits())


@pytest.mark.parametrize(
    "dp, angle, binding",
    [
        ([0.5, 0.1, -0.2], 0.3, "translation"),
        ([0.02, 0.0, 0.01], 2.0, "rotation"),
    ],
)
def test_pose_segment_finishes_together_in_the_longer_time(dp, angle, binding):
    seg = segment(dp, [1.0, 2.0, -0.5], angle)
    lim = seg.limits
    t_trans = TrapezoidalProfile(np.linalg.norm(dp), lim.linear_velocity, lim.linear_acceleration)
    t_rot = TrapezoidalProfile(angle, lim.angular_velocity, lim.angular_acceleration)
    longer = t_trans if binding == "translation" else t_rot
    assert longer.duration > min(t_trans.duration, t_rot.duration)
    assert seg.duration == pytest.approx(longer.duration, rel=1e-12)
    # Both reach the goal exactly at the end, neither before it.
    p_goal, q_goal = seg.start_p + seg.delta_p, seg.goal_quat
    p, q, V, A = seg.evaluate(seg.duration)
    assert np.allclose(p, p_goal, atol=1e-12) and rotation_angle_between(q, q_goal) < 1e-7
    assert np.all(V == 0) and np.all(A == 0)
    p, q, V, _ = seg.evaluate(0.99 * seg.duration)
    assert np.linalg.norm(p - p_goal) > 1e-6 and rotation_angle_between(q, q_goal) > 1e-6
    assert np.linalg.norm(V[:3]) > 0 and np.linalg.norm(V[3:]) > 0


def test_pose_segment_respects_limits_even_when_the_bindings_mix():
    # Translation is velocity-bound (long cruise), rotation acceleration-bound (triangle): no
    # shared profile can be as short as the longer trapezoid, and the limits still hold.
    lim = MotionLimits(1.0, 4.0, 2.0, 2.0)
    seg = PoseSegment(
        np.zeros(3), [1, 0, 0, 0], [1.0, 0, 0], axis_angle_quaternion([0, 0, 1], 1.0), lim
    )
    assert seg.duration >= seg.separate_duration
    assert seg.duration == pytest.approx(1.5)  # ṡ <= 1, s̈ <= 2 over distance 1
    for t in np.linspace(0, seg.duration, 301):
        _, _, V, A = seg.evaluate(t)
        assert np.linalg.norm(V[:3]) <= lim.linear_velocity + 1e-12
        assert np.linalg.norm(V[3:]) <= lim.angular_velocity + 1e-12
        assert np.linalg.norm(A[:3]) <= lim.linear_acceleration + 1e-12
        assert np.linalg.norm(A[3:]) <= lim.angular_acceleration + 1e-12


def test_pose_segment_velocities_match_finite_differences():
    seg = segment([0.3, -0.2, 0.1], [0.2, 1.0, 0.4], 1.2)
    for t in np.linspace(0.02, seg.duration - 0.02, 41):
        p_plus, q_plus, V_plus, _ = seg.evaluate(t + H)
        p_minus, q_minus, V_minus, _ = seg.evaluate(t - H)
        _, q, V, A = seg.evaluate(t)
        assert (p_plus - p_minus) / (2 * H) == pytest.approx(V[:3], abs=1e-6)
        # q̇ = ½ [0; ω] ∗ q with ω in W, so ω = 2 vec(q̇ ∗ q⁻¹).
        q_dot = (q_plus - q_minus) / (2 * H)
        omega = 2 * quat_multiply(q_dot, conj(q))[1:]
        assert omega == pytest.approx(V[3:], abs=1e-6)
        if not near_switch(seg.profile, t):
            assert (V_plus - V_minus) / (2 * H) == pytest.approx(A, abs=1e-4)


def test_slerp_takes_the_short_way_and_ignores_the_goal_sign():
    p0, p1 = np.zeros(3), np.array([0.1, 0.0, 0.0])
    goal = quat_multiply(axis_angle_quaternion([0, 1, 0], 2.5), Q0)
    a = PoseSegment(p0, Q0, p1, goal)
    b = PoseSegment(p0, Q0, p1, -goal)
    assert a.angle == pytest.approx(2.5) and b.angle == pytest.approx(2.5)
    assert a.duration == b.duration
    for t in np.linspace(0, a.duration, 23):
        for xa, xb in zip(a.evaluate(t), b.evaluate(t), strict=True):
            assert np.allclose(xa, xb, atol=1e-12)
    # A goal 2.5 rad one way is 2π − 2.5 the other: the short way is taken (Θ <= π).
    far = quat_multiply(axis_angle_quaternion([0, 1, 0], 2 * math.pi - 0.4), Q0)
    assert PoseSegment(p0, Q0, p1, far).angle == pytest.approx(0.4)


def test_zero_length_segments():
    p = np.array([0.1, 0.2, 0.3])
    still = PoseSegment(p, Q0, p, Q0)
    assert still.duration == 0.0
    for t in (-1.0, 0.0, 1.0):
        x, q, V, A = still.evaluate(t)
        assert np.array_equal(x, p) and np.allclose(q, Q0) and not V.any() and not A.any()
    turn = PoseSegment(p, Q0, p, quat_multiply(axis_angle_quaternion([1, 0, 0], 0.5), Q0))
    lim = turn.limits
    expected = TrapezoidalProfile(0.5, lim.angular_velocity, lim.angular_acceleration).duration
    assert turn.duration == pytest.approx(expected)
    assert not turn.evaluate(0.5 * turn.duration)[2][:3].any()
    move = PoseSegment(p, Q0, p + [0.2, 0, 0], -Q0)
    expected = TrapezoidalProfile(0.2, lim.linear_velocity, lim.linear_acceleration).duration
    assert move.duration == pytest.approx(expected)
    assert not move.evaluate(0.5 * move.duration)[2][3:].any()


def test_pose_trajectory_reaches_each_waypoint_at_its_segment_end():
    p0 = np.array([0.5, 0.0, 1.0])
    waypoints = [
        (p0 + [0.2, 0.0, 0.0], quat_multiply(axis_angle_quaternion([0, 0, 1], 0.6), Q0)),
        (p0 + [0.2, 0.1, 0.0], quat_multiply(axis_angle_quaternion([0, 0, 1], 0.6), Q0)),
        (p0 + [0.2, 0.1, 0.0], -Q0),
        (p0, Q0),
    ]
    traj = PoseTrajectory(p0, Q0, waypoints, MotionLimits(), t0=2.0)
    durations = [s.duration for s in traj.segments]
    assert traj.end_time == pytest.approx(2.0 + sum(durations))
    assert traj.duration == pytest.approx(sum(durations))
    t = 2.0
    for k, (p_k, q_k) in enumerate(waypoints):
        assert traj.segment_index(t + 0.5 * durations[k]) == k
        t += durations[k]
        p, q, V, A = traj.evaluate(t)
        assert np.allclose(p, p_k, atol=1e-12) and rotation_angle_between(q, q_k) < 1e-7
        assert not V.any() and not A.any()
        assert traj.done(t) == (k == len(waypoints) - 1)
    assert not traj.done(traj.end_time - 1e-3) and traj.done(traj.end_time + 1.0)
    assert traj.segment_index(0.0) == 0 and traj.segment_index(100.0) == len(waypoints) - 1
    # Held at rest outside [t0, end].
    assert np.allclose(traj.evaluate(0.0)[0], p0) and np.allclose(traj.evaluate(99.0)[0], p0)


def test_pose_trajectory_is_continuous_across_segments():
    p0 = np.zeros(3)
    waypoints = [
        ([0.1, 0, 0], axis_angle_quaternion([0, 0, 1], 0.4)),
        ([0.1, 0.1, 0], axis_angle_quaternion([0, 0, 1], -0.4)),
    ]
    traj = PoseTrajectory(p0, [1, 0, 0, 0], waypoints, t0=0.0)
    t = np.linspace(0.0, traj.end_time, 4001)
    x = [traj.evaluate(ti) for ti in t]
    p = np.array([xi[0] for xi in x])
    q = np.array([xi[1] for xi in x])
    V = np.array([xi[2] for xi in x])
    dt = t[1] - t[0]
    lim = traj.limits
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() <= lim.linear_velocity * dt * 1.001
    # The quaternion's sign never flips, so its samples are close too.
    assert np.linalg.norm(np.diff(q, axis=0), axis=1).max() <= lim.angular_velocity * dt
    assert (
        np.abs(np.diff(V, axis=0)).max()
        <= max(lim.linear_acceleration, lim.angular_acceleration) * dt * 1.001
    )


def test_empty_trajectory_holds_the_start_pose():
    traj = PoseTrajectory([1, 2, 3], [0, 0, 0, 2], [], t0=1.0)
    assert traj.end_time == 1.0 and traj.done(1.0) and traj.segment_index(5.0) == -1
    p, q, V, A = traj.evaluate(3.0)
    assert np.array_equal(p, [1, 2, 3]) and np.array_equal(q, [0, 0, 0, 1]) and not V.any()


def test_pose_trajectory_rejects_malformed_waypoints():
    with pytest.raises(ValueError, match="waypoint 1 quaternion"):
        PoseTrajectory(
            np.zeros(3), [1, 0, 0, 0], [(np.zeros(3), [1, 0, 0, 0]), (np.ones(3), [0, 0, 0])]
        )
    with pytest.raises(ValueError, match="waypoint 0 must be a pair"):
        PoseTrajectory(np.zeros(3), [1, 0, 0, 0], [np.zeros(3)])
