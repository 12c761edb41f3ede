"""Kinematic rollouts of hand-guiding under the full hierarchy: the speed cap holds under any
push, a guided tool does not give way when the other arm moves, and no start state makes the
command jump."""

import numpy as np
import pytest

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.hierarchy import build_hierarchy, command_limits, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP
from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
from canopies_drake.kinematics import RobotKinematics, integrate_command
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions
from canopies_drake.safety_audit import SafetyAudit
from canopies_drake.spatial import rotation_to_quaternion

SIDES = ("left", "right")


@pytest.fixture(scope="module")
def setup():
    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)

    def core(name):
        h = build_hierarchy(
            load_hierarchy_config(name), robot, controller, kin.point_names, home[3:], base_yaw=0.0
        )
        return HQPController(kin, h, HierarchicalQP(18), controller.faults, controller.period)

    return robot, controller, kin, home, core


def references(kin, q, offset=None):
    state = kin.compute(q, np.zeros(2))
    refs = {
        s: EndEffectorReference(
            state.frames[f"{s}_tcp"].p_W.copy(),
            rotation_to_quaternion(state.frames[f"{s}_tcp"].R_W),
        )
        for s in SIDES
    }
    for side, dp in (offset or {}).items():
        refs[side].p = refs[side].p + dp
    return refs


@pytest.mark.parametrize("hierarchy", ["figure8_hand_guiding", "figure11_admittance_posture"])
@pytest.mark.parametrize("direction", [[1, 0, 0], [0, -1, 0], [0, 0, 1], [0.6, -0.5, 0.62]])
def test_a_guided_tool_never_exceeds_the_speed_cap_under_an_80_N_push(setup, hierarchy, direction):
    robot, controller, kin, home, make = setup
    core = make(hierarchy)
    q = home.copy()
    refs = references(kin, q)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    wrench = {"right": np.r_[80.0 * d, np.zeros(3)]}
    p = kin.compute(q).frames["right_tcp"].p_W.copy()
    speeds = []
    for _ in range(150):
        result = core.tick(
            q, TaskInputs(references=refs, wrench_W=wrench), np.zeros(2), mode=[0, 1]
        )
        assert not result.stopped
        q = integrate_command(q, result.qdot, controller.period)
        p_next = kin.compute(q).frames["right_tcp"].p_W.copy()
        speeds.append(np.linalg.norm(p_next - p) / controller.period)
        p = p_next
    # Uncapped, 80 N / K_d = 0.32 m/s. The cap is on J q̇ at the tick's midpoint, which is the
    # Euler step's chord up to the change of q̇ between ticks.
    assert max(speeds) <= controller.guided_max_tool_speed * 1.0005
    assert max(speeds) > 0.8 * controller.guided_max_tool_speed  # and the tool does move


def test_the_speed_cap_holds_over_the_tick_where_the_jacobian_turns(setup):
    """A start of the safety campaign (bench/safety_campaign.py, seed 377) where the right arm's
    Jacobian turns within a tick: pushed at 77 N toward the torso, its tool's chord over a tick
    went 0.6 % past the cap while J(q_k) q̇ met it exactly. The rows take the Jacobian at the
    tick's midpoint, so the chord meets the cap too, up to the change of the command between
    ticks (0.08 % here)."""
    robot, controller, kin, home, make = setup
    core = make("figure11_admittance_posture")
    q = np.zeros(19)
    q[3:13] = [-0.0662, 0.1522, 0.9188, -0.1377, 0.3825, -1.366, -0.336, 1.2783, 0.2331, 0.7153]
    q[13:] = [0.0341, 0.0211, -1.4196, 0.1347, 0.6146, 0.1256]
    head = np.array([0.2281, 0.1308])
    refs = references(kin, q)
    state = kin.compute(q, head)
    p = state.frames["right_tcp"].p_W.copy()
    speeds = []
    for _ in range(150):
        d = state.point("torso_top").p_W - state.frames["right_tcp"].p_W
        wrench = {"right": np.r_[77.2 * d / np.linalg.norm(d), np.zeros(3)]}
        result = core.tick(q, TaskInputs(references=refs, wrench_W=wrench), head, mode=[0, 1])
        assert not result.stopped
        q = integrate_command(q, result.qdot, controller.period)
        state = kin.compute(q, head)
        speeds.append(np.linalg.norm(state.frames["right_tcp"].p_W - p) / controller.period)
        p = state.frames["right_tcp"].p_W.copy()
    assert max(speeds) <= controller.guided_max_tool_speed * 1.001
    assert max(speeds) > 0.95 * controller.guided_max_tool_speed  # the cap binds


def test_a_guided_tool_stays_put_while_the_other_arm_follows_a_10_cm_step(setup):
    """The left tool is guided and nobody touches it; the right tool tracks a reference that
    steps 10 cm sideways, which moves the torso and base too. The left tool stays within 1 mm."""
    robot, controller, kin, home, make = setup
    core = make("figure11_admittance_posture")
    q = home.copy()
    refs = references(kin, q, {"right": np.array([0.0, -0.1, 0.0])})
    left0 = kin.compute(q).frames["left_tcp"].p_W.copy()
    right_target = refs["right"].p.copy()
    drift = 0.0
    for _ in range(300):
        result = core.tick(q, TaskInputs(references=refs), np.zeros(2), mode=[1, 0])
        q = integrate_command(q, result.qdot, controller.period)
        drift = max(drift, float(np.linalg.norm(kin.compute(q).frames["left_tcp"].p_W - left0)))
    assert drift < 1e-3
    right = kin.compute(q).frames["right_tcp"].p_W
    assert np.linalg.norm(right - right_target) < 2e-3  # the step was taken


def test_no_start_state_makes_the_command_jump(setup):
    """Random starts, many of them centimetres inside a safety threshold or past a joint limit:
    every command stays within one rate step of the previous one (from rest at the start), so
    no joint flips from one velocity limit to the other."""
    robot, controller, kin, home, make = setup
    core = make("figure11_admittance_posture")
    audit = SafetyAudit(robot, controller)
    _, _, v_lo, v_hi = command_limits(robot)
    step = np.maximum(-v_lo, v_hi) / controller.acceleration_time * controller.period
    rng = np.random.default_rng(3)
    inside = 0
    for _ in range(30):
        q = home.copy()
        q[5:] += rng.uniform(-1.0, 1.0, 14)
        inside += audit(q).worst < -0.03
        core.reset()
        refs = references(kin, q)
        previous = np.zeros(18)
        for _ in range(30):
            result = core.tick(q, TaskInputs(references=refs), np.zeros(2), mode=[0, 0])
            # Up to the solver's 1e-6 relaxation of the box it fixes for the levels below.
            assert np.all(np.abs(result.qdot - previous) <= step + 1e-5)
            previous = result.qdot
            q = integrate_command(q, result.qdot, controller.period)
    assert inside >= 5  # the draw did include starts deep inside a threshold
