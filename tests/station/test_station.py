"""The simulated station: velocity servos, unicycle base, wrist F/T, bunch cut/grasp/release."""

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from canopies_drake.bunch_geometry import P_PG
from canopies_drake.joint_order import ARM_JOINTS, COMMANDED_VELOCITIES, MEASURED_JOINTS
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions, make_parser
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.attachments import _spring_damper
from canopies_drake.station_config import BunchConfig
from canopies_drake.station_rig import StationRig

G = 9.81
TOOL_MASS = 0.65


class Rig(StationRig):
    """The station rig with the wrist wrench in W."""

    def wrench_W(self, side):
        """The raw wrist wrench's force re-expressed in W."""
        R_WS = self.frame_pose(f"{side}_tool_link").rotation()
        return R_WS @ self.out(f"wrench_S_{side}")[:3]


def quiet_scenario(bunches=()):
    scenario = load_scenario("home_pose")
    scenario.station.wrist_ft.force_noise_std = 0.0
    scenario.station.wrist_ft.torque_noise_std = 0.0
    scenario.vineyard.bunches = list(bunches)
    return scenario


def test_constant_velocity_commands_are_tracked():
    """Each torso/arm joint tracks its own constant command: steady-state error < 1 %."""
    robot = load_robot_config()
    rig = Rig(quiet_scenario(), robot)
    rng = np.random.default_rng(3)
    command = np.zeros(18)
    command[2:] = rng.choice([-1, 1], 16) * rng.uniform(0.1, 0.3, 16)
    command[3] = 0.05  # lift, m/s
    rig.set("joint_velocity_command", command)
    rig.advance(0.6)
    q0 = rig.out("joint_position_measured")
    rig.advance(0.4)
    v = rig.out("joint_velocity_measured")
    q1 = rig.out("joint_position_measured")
    # Measured layout has the base as 3 entries; torso/arms are entries 3.. (commanded 2..).
    np.testing.assert_allclose(v[3:], command[2:], rtol=0.01, atol=2e-3)
    np.testing.assert_allclose((q1 - q0)[3:] / 0.4, command[2:], rtol=0.01, atol=2e-3)


def test_base_follows_the_unicycle_without_lateral_slip():
    robot = load_robot_config()
    rig = Rig(quiet_scenario(), robot)
    command = np.zeros(18)
    command[:2] = (0.3, 0.25)  # v [m/s], ω [rad/s]
    rig.set("joint_velocity_command", command)
    rig.advance(0.8)
    for _ in range(4):
        rig.advance(0.2)
        x_dot, y_dot, yaw_rate = rig.out("joint_velocity_measured")[:3]
        yaw = rig.out("joint_position_measured")[2]
        forward = x_dot * np.cos(yaw) + y_dot * np.sin(yaw)
        lateral = -x_dot * np.sin(yaw) + y_dot * np.cos(yaw)
        assert forward == pytest.approx(0.3, rel=0.01)
        assert abs(lateral) < 1e-3
        assert yaw_rate == pytest.approx(0.25, rel=0.01)
    assert rig.out("joint_position_measured")[2] == pytest.approx(0.25 * 1.6, rel=0.02)


def test_wrist_ft_reads_tool_weight_and_pushes_with_documented_sign():
    robot = load_robot_config()
    rig = Rig(quiet_scenario(), robot)
    rig.advance(0.5)
    for side in ("left", "right"):
        np.testing.assert_allclose(rig.wrench_W(side), [0, 0, -TOOL_MASS * G], atol=0.02)
    push = np.array([5.0, -3.0, 2.0])
    rig.set("wrench_external_W_left", np.concatenate((push, np.zeros(3))))
    rig.advance(0.5)  # the stiff servos hold the arm; at rest the sensor reads the push
    np.testing.assert_allclose(rig.wrench_W("left"), push + [0, 0, -TOOL_MASS * G], atol=0.05)
    np.testing.assert_allclose(rig.wrench_W("right"), [0, 0, -TOOL_MASS * G], atol=0.02)


def test_wrist_ft_bias_and_noise_are_applied_and_repeatable():
    robot = load_robot_config()
    scenario = quiet_scenario()
    scenario.station.wrist_ft.bias = [1.0, 0, 0, 0, 0, 0.1]
    scenario.station.wrist_ft.force_noise_std = 0.2
    runs = []
    for _ in range(2):
        rig = Rig(scenario, robot)
        samples = []
        for _ in range(200):
            rig.advance(0.002)
            samples.append(rig.out("wrench_S_left"))
        runs.append(np.array(samples))
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.std(np.diff(runs[0][:, 1])) == pytest.approx(0.2 * np.sqrt(2), rel=0.25)


def _pose_over_box(robot):
    """Joint positions (measured layout) with the left TCP over the box, approach pointing down."""
    plant = MultibodyPlant(0.0)
    make_parser(plant).AddModels(url=robot.model_url)
    plant.Finalize()
    ik = InverseKinematics(plant)
    tcp = plant.GetFrameByName("left_tcp")
    target = np.array([0.30, 0.0, 0.95])
    ik.AddPositionConstraint(tcp, [0, 0, 0], plant.world_frame(), target - 0.005, target + 0.005)
    ik.AddOrientationConstraint(
        tcp, RotationMatrix(), plant.world_frame(), RotationMatrix.MakeXRotation(np.pi), 0.05
    )
    names = [n for n in MEASURED_JOINTS if n not in ARM_JOINTS["left"]]
    home = home_positions(robot)
    q = ik.q()
    for name in names:  # everything but the left arm stays at home
        j = plant.GetJointByName(name)
        value = home[MEASURED_JOINTS.index(name)]
        ik.prog().AddBoundingBoxConstraint(value, value, q[j.position_start()])
    guess = np.zeros(plant.num_positions())
    for name in MEASURED_JOINTS:
        guess[plant.GetJointByName(name).position_start()] = home[MEASURED_JOINTS.index(name)]
    result = Solve(ik.prog(), guess)
    assert result.is_success()
    qs = result.GetSolution(q)
    q0 = home.copy()
    for name in ARM_JOINTS["left"]:
        q0[MEASURED_JOINTS.index(name)] = qs[plant.GetJointByName(name).position_start()]
    return q0, target


def test_bunch_is_held_on_the_vine_cut_carried_weighed_and_dropped_into_the_box():
    robot = load_robot_config()
    q0, p_WT = _pose_over_box(robot)
    mass = 0.25
    # The bunch grows where the left tool's centre point is, so closing the gripper grasps it.
    top = p_WT - P_PG
    bunch = BunchConfig(name="bunch", peduncle_top=list(top), mass=mass)
    rig = Rig(quiet_scenario([bunch]), robot, q0=q0)
    body = rig.station.plant.GetBodyByName("peduncle", rig.station.bunches[0].model_instance)

    def bunch_position():
        return body.EvalPoseInWorld(
            rig.station.plant.GetMyContextFromRoot(rig.context)
        ).translation()

    rig.advance(0.5)
    assert list(rig.out("bunch_status")) == [1, 0]  # on the vine, not held
    np.testing.assert_allclose(bunch_position(), top, atol=3e-3)  # the vine holds it
    before = rig.wrench_W("left")
    np.testing.assert_allclose(before, [0, 0, -TOOL_MASS * G], atol=0.03)

    rig.set("tool_command_left", [1.0, 0.0])  # close the gripper
    rig.advance(0.5)
    assert list(rig.out("bunch_status")) == [1, 1]  # held by the left gripper, still on the vine
    rig.set("tool_command_left", [1.0, 1.0])  # cut
    rig.advance(1.0)
    assert list(rig.out("bunch_status")) == [0, 1]
    after = rig.wrench_W("left")
    np.testing.assert_allclose(after - before, [0, 0, -mass * G], atol=0.03)

    rig.set("tool_command_left", [0.0, 0.0])  # open: release over the box
    rig.advance(2.0)
    assert list(rig.out("bunch_status")) == [0, 0]
    box = rig.frame_pose("collecting_box")
    p_box_bunch = box.inverse() @ bunch_position()
    assert abs(p_box_bunch[0]) < 0.2 and abs(p_box_bunch[1]) < 0.25  # inside the walls
    assert 0.0 < p_box_bunch[2] < 0.35  # resting low in the box, not on the floor outside
    assert np.linalg.norm(rig.out("joint_velocity_measured")) < 0.05
    np.testing.assert_allclose(rig.wrench_W("left"), before, atol=0.03)


def test_command_vector_names_are_the_commanded_layout():
    assert COMMANDED_VELOCITIES[0:2] == ("base_v", "base_omega")


def _spring_run(omega, h, implicit, e0=0.02, zeta=0.7, seconds=2.0):
    """A 0.25 kg mass on the attachments' spring–damper under gravity, stepped as the discrete
    plant steps it (v⁺ = v + h (F/m + g), x⁺ = x + h v⁺); returns the error e = x − anchor."""
    m = 0.25
    k, c = m * omega**2, 2 * zeta * m * omega
    g = np.array([0.0, 0.0, -G])
    step = np.array([h if implicit else 0.0, omega**2, 1.0, *g])
    if implicit:
        step[2] = 1.0 / (1.0 + 2 * zeta * omega * h + (omega * h) ** 2)
    e, v = np.array([e0, 0.0, 0.0]), np.zeros(3)
    errors = []
    for _ in range(round(seconds / h)):
        F = _spring_damper(e, v, k, c, step, True)
        v = v + h * (F / m + g)
        e = e + h * v
        errors.append(e.copy())
    return np.array(errors), (k, c, m, g)


def test_attachment_springs_are_backward_euler_and_stable_at_large_steps():
    omega, h = 60.0, 0.01
    e, (k, c, m, g) = _spring_run(omega, h, implicit=True)
    # The force is the end-of-step one: it equals −k e⁺ − c v⁺ of the step it produced.
    e0, v0 = np.array([0.02, 0.0, 0.0]), np.zeros(3)
    step = np.array([h, omega**2, 1.0 / (1.0 + 2 * 0.7 * omega * h + (omega * h) ** 2), *g])
    F = _spring_damper(e0, v0, k, c, step, True)
    v1 = v0 + h * (F / m + g)
    np.testing.assert_allclose(F, -k * (e0 + h * v1) - c * v1, atol=1e-12)
    # It settles at the static sag g/ω² and decays without overshooting the 2 cm start.
    np.testing.assert_allclose(e[-1], g / omega**2, atol=1e-6)
    assert np.abs(e[:, 0]).max() <= 0.02
    # Stable far beyond the explicit spring's limit; the explicit one diverges there.
    stiff, _ = _spring_run(300.0, h, implicit=True)
    np.testing.assert_allclose(stiff[-1], g / 300.0**2, atol=1e-6)
    explicit, _ = _spring_run(300.0, h, implicit=False, seconds=0.5)
    assert np.abs(explicit[-1]).max() > 1.0
    # At small steps the two agree (the explicit spring–damper is the h → 0 limit).
    fine_implicit, _ = _spring_run(omega, 1e-4, implicit=True, seconds=0.2)
    fine_explicit, _ = _spring_run(omega, 1e-4, implicit=False, seconds=0.2)
    np.testing.assert_allclose(fine_implicit, fine_explicit, atol=1e-4)


@pytest.mark.parametrize("joint", ["right_arm_7", "right_arm_1", "torso_yaw"])
def test_a_ramp_at_the_controllers_rate_limit_does_not_overshoot_the_velocity_limit(joint):
    """The controller's fastest command (a reversal at its rate limit, up to 0.95 of the
    velocity limit) is followed without overshoot past the limit, also where the drive
    saturates: the wrist's 10 N·m over its 1 kg·m² reflected inertia cannot follow the
    9.75 rad/s² ramp, and its reference must not wind up meanwhile (field run 54 measured
    right_arm_7 at 1.147x its limit)."""
    robot = load_robot_config()
    rig = Rig(quiet_scenario(), robot)
    k = COMMANDED_VELOCITIES.index(joint)
    limit = robot.limit(joint).velocity[1]
    rate = limit / 0.2  # controller.acceleration_time
    command = np.zeros(18)
    peak = 0.0
    for i in range(80):
        command[k] = max(0.5 * limit - rate * 0.01 * i, -0.95 * limit)
        rig.set("joint_velocity_command", command)
        rig.advance(0.01)
        peak = max(peak, abs(rig.out("joint_velocity_measured")[k + 1]))
    assert peak <= 1.0 * limit
    assert peak >= 0.9 * limit
