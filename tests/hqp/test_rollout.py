"""Kinematic rollouts of the full controller tick: the CBFs hold while a lower level pushes.

Section 6.1.1 of the paper: the Figure 4 hierarchy, joint velocity limits cut to ±0.5 rad/s, and
a sinusoidal joint motion at the lowest level that, unchecked, would drive every arm joint
through its limits, the arms into each other and into the base.
"""

import numpy as np

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP
from canopies_drake.hqp.tasks import TaskInputs
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.kinematics import integrate_command as advance
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions


def sinusoid(t):
    """The paper's q_d, q̇_d: 3 sin(2π t/25) and 0.75 sin(2π t/25) on every arm joint."""
    s = np.sin(2 * np.pi * t / 25)
    mask = np.r_[np.zeros(2), np.ones(14)]
    return 3 * s * mask, 0.75 * s * mask


def test_safety_rollout_keeps_every_cbf_nonnegative():
    """One full 25 s period of the sinusoid (2500 ticks at 100 Hz)."""
    seconds = 25.0
    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config("figure4_safety"),
        robot,
        controller,
        kin.point_names,
        home[3:],
        velocity_scale=0.5 / 1.95,
    )
    core = HQPController(kin, hierarchy, HierarchicalQP(18))
    q, T = home.copy(), controller.period
    worst = {}
    moved_far = 0.0
    for k in range(int(seconds / T)):
        target, rate = sinusoid(k * T)
        result = core.tick(q, TaskInputs(posture=home[3:] + target, posture_rate=rate))
        assert result.solution.ok
        for name, rows in hierarchy.last_rows.items():
            if rows.h is not None:
                worst[name] = min(worst.get(name, np.inf), float(np.min(rows.h)))
        assert np.all(
            np.abs(result.qdot[2:])
            <= 0.5 * np.r_[0.7 / 1.95, 0.2 / 1.95, np.ones(14)] * 1.95 + 1e-6
        )
        q = advance(q, result.qdot, T)
        moved_far = max(moved_far, float(np.max(np.abs(q[5:] - home[5:]))))
    # Every CBF value stayed >= 0 (to second order in one tick), and the motion was large.
    assert min(worst.values()) > -2e-3, worst
    assert moved_far > 0.5
    # Joint positions never beyond Table 1.
    lo = [j.position[0] for j in robot.joints]
    hi = [j.position[1] for j in robot.joints]
    assert np.all(q[3:] >= np.array(lo) - 1e-3) and np.all(q[3:] <= np.array(hi) + 1e-3)


def test_non_finite_inputs_stop_the_robot_and_say_why():
    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config("figure8_hand_guiding"), robot, controller, kin.point_names, home[3:]
    )
    core = HQPController(kin, hierarchy, HierarchicalQP(18))
    push = np.array([0.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    moving = core.tick(home, TaskInputs(wrench_W={"right": push}))
    assert moving.solution.ok and np.linalg.norm(moving.qdot) > 0
    for q, wrench, port in (
        (home, np.full(6, np.nan), "wrench_W_external_right"),
        (np.where(np.arange(19) == 7, np.nan, home), push, "joint_position_measured"),
    ):
        core.reset()
        result = core.tick(q, TaskInputs(wrench_W={"right": wrench}))
        assert result.stopped and port in result.solution.message
        assert [e.fault for e in result.events if e.kind == "fault"] == ["non_finite_input"]
        assert np.array_equal(result.qdot, np.zeros(18))
        # The CBF values still come from the measured state when it is finite.
        assert (result.h is not None) == (port != "joint_position_measured")
    # v(t - T) is the stopped command: the next good tick starts from rest.
    assert np.array_equal(core.previous_qdot, np.zeros(18))
