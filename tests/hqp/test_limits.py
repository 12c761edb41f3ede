"""Limits on the command: the rate window of the joint limits and the guided tools' speed cap."""

import numpy as np
import pytest

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.hierarchy import command_limits
from canopies_drake.hqp.limits import _CIRCUMRADIUS, _DIRECTIONS, JointLimits, ToolSpeedLimit
from canopies_drake.hqp.solver import HierarchicalQP, Level
from canopies_drake.hqp.tasks import TaskInputs
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions


@pytest.fixture(scope="module")
def setup():
    robot = load_robot_config()
    controller = load_controller_config()
    q_lo, q_hi, v_lo, v_hi = command_limits(robot)
    a = np.maximum(-v_lo, v_hi) / controller.acceleration_time
    limits = JointLimits(q_lo, q_hi, v_lo, v_hi, controller.joint_limit_gain, a, 0.01)
    return robot, RobotKinematics(robot), limits, (q_lo, q_hi, v_lo, v_hi, a)


class State:
    def __init__(self, q):
        self.q = q


def test_every_command_is_within_one_rate_step_of_the_last(setup):
    """From any start and any previous command within the limits, the box allows only commands
    within a T of the previous one, inside the velocity limits, and its bounds never cross."""
    robot, _, limits, (q_lo, q_hi, v_lo, v_hi, a) = setup
    rng = np.random.default_rng(0)
    home = home_positions(robot)
    for _ in range(2000):
        q = home.copy()
        q[3:] = rng.uniform(q_lo[2:] - 0.2, q_hi[2:] + 0.2)  # inside, near and past the limits
        previous = rng.uniform(v_lo, v_hi)
        rows = limits.rows(State(q), TaskInputs(previous_qdot=previous))
        assert np.all(rows.lower <= rows.upper)
        assert np.all(rows.lower >= v_lo - 1e-12) and np.all(rows.upper <= v_hi + 1e-12)
        # Either within one rate step, or (limit wins) the point nearest the rate window.
        step = a * 0.01
        inside = (rows.upper >= previous - step - 1e-12) & (rows.lower <= previous + step + 1e-12)
        pinned = rows.lower == rows.upper
        assert np.all(inside | pinned)


def test_a_start_inside_a_limit_recovers_gradually(setup):
    """A joint 0.1 rad past its upper limit, at rest: the CBF asks for a 1 rad/s recovery; the
    command ramps to it one rate step per tick instead of jumping there."""
    robot, _, limits, (q_lo, q_hi, v_lo, v_hi, a) = setup
    q = home_positions(robot)
    j = 6  # command index of left_arm_3; measured index 7
    q[j + 1] = q_hi[j] + 0.1
    previous = np.zeros(18)
    commands = []
    for _ in range(15):
        rows = limits.rows(State(q), TaskInputs(previous_qdot=previous))
        previous = np.clip(np.zeros(18), rows.lower, rows.upper)  # the least motion allowed
        commands.append(previous[j])
    steps = np.abs(np.diff(np.r_[0.0, commands]))
    assert np.all(steps <= a[j] * 0.01 + 1e-12)
    # The CBF's recovery, φ h = 10 x 0.1 rad/s, reached after six ticks.
    assert commands[-1] == pytest.approx(-1.0) and commands[4] > -1.0


def test_the_rate_window_never_carries_a_joint_past_its_limit_within_a_tick():
    """A joint driven toward its limit faster than the CBF allows (the rate window and the CBF
    interval do not meet): it brakes as hard as the rate allows, but never so little that the
    next tick would find it past the limit."""
    limits = JointLimits(
        [-np.inf, -1.0] + [-1.0] * 16,
        [np.inf, 1.0] + [1.0] * 16,
        -2 * np.ones(18),
        2 * np.ones(18),
        10.0,
        1.0,
        0.01,
    )
    q = np.zeros(19)
    q[2] = 0.99  # yaw, 1 cm below its limit: the CBF allows at most 0.1 rad/s
    previous = np.zeros(18)
    previous[1] = 1.5  # still turning at 1.5 rad/s; the window is 1.49..1.51
    rows = limits.rows(State(q), TaskInputs(previous_qdot=previous))
    assert rows.lower[1] == rows.upper[1] == pytest.approx(1.0)  # reaches the limit, no further
    previous[1] = 0.5  # slow enough to brake within the window: the rate limit holds
    rows = limits.rows(State(q), TaskInputs(previous_qdot=previous))
    assert rows.lower[1] == rows.upper[1] == pytest.approx(0.49)
    q[2] = 1.02  # past the limit, still moving out: stop at once, then recover at the rate
    rows = limits.rows(State(q), TaskInputs(previous_qdot=previous))
    assert rows.lower[1] == rows.upper[1] == 0.0


def test_the_speed_polytope_lies_inside_the_ball_and_touches_it():
    """Any velocity meeting the 26 half-spaces has a norm of at most the circumradius, and some
    vertex reaches it; along every row direction the cap is the row bound."""
    rng = np.random.default_rng(1)
    v = rng.normal(size=(20000, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    # The largest multiple of each direction the polytope allows.
    scale = 1.0 / np.max(np.abs(v @ _DIRECTIONS.T), axis=1)
    assert scale.max() <= _CIRCUMRADIUS + 1e-9
    assert scale.max() > 0.99 * _CIRCUMRADIUS
    assert scale.min() == pytest.approx(1.0, rel=1e-4)  # along a row direction exactly


def test_speed_cap_rows_bind_only_guided_tools(setup):
    robot, kin, _, _ = setup
    task = ToolSpeedLimit(("left", "right"), 0.25)
    state = kin.compute(home_positions(robot))
    rows = task.rows(state, TaskInputs())
    assert np.all(np.isinf(rows.upper)) and np.all(np.isinf(rows.lower))
    task.set_guided("right", True)
    rows = task.rows(state, TaskInputs())
    assert np.all(np.isinf(rows.upper[:13])) and np.allclose(rows.upper[13:], 0.25 / _CIRCUMRADIUS)
    np.testing.assert_allclose(rows.A[13:], _DIRECTIONS @ state.frames["right_tcp"].J_W[:3])
    # A QP that wants the right tool at 1 m/s along any direction gets at most 0.25 m/s.
    J = state.frames["right_tcp"].J_W[:3]
    rng = np.random.default_rng(2)
    for _ in range(20):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        solution = HierarchicalQP(18).solve(
            [Level(rows.A, rows.lower, rows.upper, "cap"), Level.equality(J, d, "tool")]
        )
        speed = np.linalg.norm(J @ solution.qdot)
        # Up to the solver's 1e-6 relaxation of fixed rows.
        assert 0.25 / _CIRCUMRADIUS - 1e-5 <= speed <= 0.25 + 1e-5
    with pytest.raises(ValueError, match="max_speed"):
        ToolSpeedLimit(("left",), float("nan"))


def test_speed_cap_bound_shrinks_by_the_chord_ratio_at_the_midpoint(setup):
    """The cap bounds the chord over the tick: where the tool moves faster at the tick's
    midpoint than at its start along the last command, the bound shrinks by that ratio; where
    it moves slower, the bound stays (the command at the start is capped too)."""
    robot, kin, _, _ = setup
    task = ToolSpeedLimit(("left", "right"), 0.25)
    task.set_guided("right", True)
    q = home_positions(robot)
    state = kin.compute(q)
    previous = np.zeros(18)
    previous[[12, 13, 15]] = [0.4, -0.3, 0.5]  # right arm joints
    q_mid = q.copy()
    q_mid[13:] += 0.3
    midpoint = kin.compute(q_mid)
    J, J_mid = state.frames["right_tcp"].J_W[:3], midpoint.frames["right_tcp"].J_W[:3]
    ratio = np.linalg.norm(J @ previous) / np.linalg.norm(J_mid @ previous)
    rows = task.rows(state, TaskInputs(previous_qdot=previous, midpoint=midpoint))
    np.testing.assert_allclose(rows.A[13:], _DIRECTIONS @ J)  # the rows keep J(q)
    assert np.all(np.isinf(rows.upper[:13]))  # the left tool is not guided
    np.testing.assert_allclose(rows.upper[13:], min(1.0, ratio) * 0.25 / _CIRCUMRADIUS)
    # Swapped, the midpoint is the slower one: the bound stays.
    rows = task.rows(midpoint, TaskInputs(previous_qdot=previous, midpoint=state))
    expected = min(1.0, 1.0 / ratio) * 0.25 / _CIRCUMRADIUS
    np.testing.assert_allclose(rows.upper[13:], expected)
    assert ratio != pytest.approx(1.0, abs=1e-3)
