"""The wrist F/T filter on the simulated station: identification, compensation, contact."""

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from canopies_drake.bunch_geometry import P_PG, bunch_mass_properties
from canopies_drake.controller_config import FTFilterConfig
from canopies_drake.ft_calibration import calibrate_contact_detector, identify_payload_in_simulation
from canopies_drake.ft_filter import add_point_mass, estimate_added_mass
from canopies_drake.joint_order import ARM_JOINTS, MEASURED_JOINTS, arm_slice
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions, make_parser
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.robot_sdf import FINGER_STROKE
from canopies_drake.station_config import BunchConfig
from canopies_drake.station_rig import StationRig
from canopies_drake.systems.ft_filter import WristFTFilter, WristKinematics

SIDE = "left"
G = 9.81
TOOL_MASS = 0.65
BIAS = [0.3, -0.2, 0.5, 0.02, -0.01, 0.03]
PERIOD = 0.002
WRIST_CMD = np.arange(arm_slice(SIDE).start + 4, arm_slice(SIDE).stop)
WRIST_Q = np.arange(arm_slice(SIDE, "measured").start + 4, arm_slice(SIDE, "measured").stop)


def scenario(bunches=None):
    """The home-pose scenario with its sensor noise (0.05 N, 0.005 N·m) and a known bias."""
    s = load_scenario("home_pose")
    assert s.station.wrist_ft.force_noise_std > 0 and s.station.wrist_ft.torque_noise_std > 0
    s.station.wrist_ft.bias = list(BIAS)
    if bunches is not None:
        s.vineyard.bunches = bunches
    return s


@pytest.fixture(scope="module")
def robot():
    return load_robot_config()


@pytest.fixture(scope="module")
def payload(robot):
    return identify_payload_in_simulation(scenario(), robot, SIDE)


@pytest.fixture(scope="module")
def thresholds(robot, payload):
    return calibrate_contact_detector(scenario(), robot, SIDE, payload, duration=1.0)


class Rig(StationRig):
    """Station plus the left wrist filter; every input fixed, the filter's outputs logged."""

    def __init__(self, robot, payload, thresholds, scenario_, q0=None):
        super().__init__(
            scenario_,
            robot,
            q0=q0,
            ft_filter=WristFTFilter(robot, SIDE, payload, thresholds),
            side=SIDE,
            logged=(
                "wrench_W_external",
                "contact",
                "wrench_S_compensated",
                "joint_position_measured",
                f"wrench_S_{SIDE}",
            ),
            period=PERIOD,
        )

    def move_wrist(self, offset, speed=1.5):
        """Drives the left wrist joints 5–7 by ``offset`` (rad) and stops."""
        q = self.last("joint_position_measured", PERIOD)[-1]
        duration = max(0.1, np.max(np.abs(offset)) / speed)
        command = np.zeros(18)
        command[WRIST_CMD] = np.asarray(offset) / duration
        self.set("joint_velocity_command", command)
        self.advance(duration)
        self.set("joint_velocity_command", np.zeros(18))
        return q[WRIST_Q] + offset


def model_tool_com_S(robot):
    """The tool's mass and centre of mass in S from the model (fingers open, cutter open)."""
    plant = MultibodyPlant(0.0)
    make_parser(plant).AddModels(url=robot.model_url)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for name in ("a", "b"):
        plant.GetJointByName(f"{SIDE}_gripper_finger_{name}").set_translation(
            context, FINGER_STROKE
        )
    names = ["tool_link", "gripper_finger_a_link", "gripper_finger_b_link", "cutter_link"]
    bodies = [plant.GetBodyByName(f"{SIDE}_{n}") for n in names]
    masses = np.array([b.get_mass(context) for b in bodies])
    p_WC = [b.EvalPoseInWorld(context) @ b.CalcCenterOfMassInBodyFrame(context) for b in bodies]
    X_WS = plant.GetFrameByName(f"{SIDE}_tool_link").CalcPoseInWorld(context)
    return masses.sum(), X_WS.inverse() @ (masses @ np.array(p_WC) / masses.sum())


def test_identification_in_simulation_recovers_the_tool_and_the_bias(robot, payload):
    mass, com_S = model_tool_com_S(robot)
    assert mass == pytest.approx(TOOL_MASS)
    assert payload.mass == pytest.approx(TOOL_MASS, rel=0.02)
    np.testing.assert_allclose(payload.com_S, com_S, atol=1.5e-3)
    np.testing.assert_allclose(payload.force_bias, BIAS[:3], atol=0.03)
    np.testing.assert_allclose(payload.torque_bias, BIAS[3:], atol=3e-3)
    # Averaged static readings fit the model down to the averaged noise.
    assert np.all(payload.residual_rms[:3] < 0.02) and np.all(payload.residual_rms[3:] < 2e-3)


def test_compensated_wrench_is_zero_at_rest_in_poses_not_used_to_identify(
    robot, payload, thresholds
):
    rig = Rig(robot, payload, thresholds, scenario())
    for offset in [(0.6, 0.5, -0.7), (-0.7, -0.6, 0.9), (0.3, 0.9, 0.4)]:
        target = rig.move_wrist(np.array(offset))
        # Starting and stopping a joint-velocity step shakes the tool (inertia the static model
        # leaves out), which the detector rightly reports; at rest again that is over.
        rig.advance(0.5)
        # (The servo holds its reference within 0.05 rad of the lagging joint while starting.)
        np.testing.assert_allclose(
            rig.last("joint_position_measured", 0.1)[:, WRIST_Q].mean(axis=0), target, atol=0.05
        )
        w = rig.last("wrench_S_compensated", 0.1).mean(axis=0)
        assert np.linalg.norm(w[:3]) < 0.03 and np.linalg.norm(w[3:]) < 5e-3, w
        assert not rig.last("contact", 0.15).any()
        assert not rig.last("wrench_W_external", 0.15).any()


def test_the_sampled_reading_is_the_one_the_last_update_used(robot, payload, thresholds):
    """``wrench_S_sampled`` (what a run folder logs as the raw reading) is the station's
    reading at the filter's last update; the station's port has moved on to the next noise
    sample since."""
    rig = Rig(robot, payload, thresholds, scenario())
    rig.advance(0.5)
    sampled = rig.filter.GetOutputPort("wrench_S_sampled").Eval(
        rig.filter.GetMyContextFromRoot(rig.context)
    )
    port = rig.station.diagram.GetOutputPort(f"wrench_S_{SIDE}")
    now = port.Eval(rig.station.diagram.GetMyContextFromRoot(rig.context)).copy()
    at_update = rig.context.Clone()
    at_update.SetTime(rig.context.get_time() - PERIOD)  # updates at the current time are due
    then = port.Eval(rig.station.diagram.GetMyContextFromRoot(at_update))
    np.testing.assert_array_equal(sampled, then)
    assert not np.array_equal(sampled, now)


def test_noise_is_not_contact_and_a_5_newton_push_is_measured_in_world(robot, payload, thresholds):
    rig = Rig(robot, payload, thresholds, scenario())
    rig.advance(3.0)
    assert not rig.last("contact", 3.0).any()
    assert not rig.last("wrench_W_external", 3.0).any()  # zero, not just small

    push = np.array([3.0, 0.0, -4.0])  # 5 N, at the TCP, in W
    rig.set(f"wrench_external_W_{SIDE}", np.concatenate((push, np.zeros(3))))
    rig.advance(0.4)
    assert rig.last("contact", 0.3).all()
    h = rig.last("wrench_W_external", 0.2).mean(axis=0)
    assert np.linalg.norm(h[:3] - push) < 0.03 * 5.0, h
    assert np.linalg.norm(h[3:]) < 0.02  # about the TCP, where the push acts

    rig.set(f"wrench_external_W_{SIDE}", np.zeros(6))  # let go: the arm rings for ~0.3 s
    rig.advance(0.5)
    assert not rig.last("contact", 0.15).any()


def test_the_noise_estimate_firms_up_while_the_robot_holds_still(robot, payload, thresholds):
    """Zeroing weighs the noise over 0.35 s only, so the thresholds start at the estimate's 99 %
    bound; held still, they tighten toward k σ of the noise the detector sees, and the noise
    (10x the field's) never reads as contact."""
    s = scenario()
    s.station.wrist_ft.force_noise_std, s.station.wrist_ft.torque_noise_std = 0.5, 0.05
    rig = Rig(robot, payload, thresholds, s)
    rig.advance(0.6)
    context = rig.filter.GetMyContextFromRoot(rig.context)
    zeroed = rig.filter.detector_thresholds(context)
    rig.advance(20.0)
    firm = rig.filter.detector_thresholds(context)
    assert not rig.last("contact", 20.0).any()
    sigma = rig.last("wrench_S_compensated", 20.0).std(axis=0)  # the noise the detector sees
    np.testing.assert_allclose(firm.std, sigma, rtol=0.06)
    config = FTFilterConfig()
    floor = np.array([config.force_floor] * 3 + [config.torque_floor] * 3)
    k_sigma = (firm.threshold - floor) / sigma
    assert np.all(k_sigma < 1.1 * config.threshold_sigma), k_sigma
    assert np.all(k_sigma > config.threshold_sigma * 0.95), k_sigma
    # From the zeroing window alone (175 samples at 500 Hz, worth ~35 independent ones) the
    # bound is ~1.4x as wide, less where that window's σ̂ came out low.
    assert np.mean((zeroed.threshold - floor) / (firm.threshold - floor)) > 1.2


def pose_over_box(robot):
    """Joint positions with the left TCP over the box, approach pointing down (IK)."""
    plant = MultibodyPlant(0.0)
    make_parser(plant).AddModels(url=robot.model_url)
    plant.Finalize()
    ik = InverseKinematics(plant)
    target = np.array([0.30, 0.0, 0.95])
    ik.AddPositionConstraint(
        plant.GetFrameByName("left_tcp"),
        [0, 0, 0],
        plant.world_frame(),
        target - 0.005,
        target + 0.005,
    )
    ik.AddOrientationConstraint(
        plant.GetFrameByName("left_tcp"),
        RotationMatrix(),
        plant.world_frame(),
        RotationMatrix.MakeXRotation(np.pi),
        0.05,
    )
    home = home_positions(robot)
    q = ik.q()
    guess = np.zeros(plant.num_positions())
    for i, name in enumerate(MEASURED_JOINTS):
        k = plant.GetJointByName(name).position_start()
        guess[k] = home[i]
        if name not in ARM_JOINTS["left"]:
            ik.prog().AddBoundingBoxConstraint(home[i], home[i], q[k])
    result = Solve(ik.prog(), guess)
    assert result.is_success()
    q0 = home.copy()
    for name in ARM_JOINTS["left"]:
        k = plant.GetJointByName(name).position_start()
        q0[MEASURED_JOINTS.index(name)] = result.GetSolution(q)[k]
    return q0, target


def test_a_grasped_bunch_is_weighed_and_compensated(robot, payload, thresholds):
    q0, p_WT = pose_over_box(robot)
    mass = 0.25
    bunch = BunchConfig(name="bunch", peduncle_top=list(p_WT - P_PG), mass=mass)
    rig = Rig(robot, payload, thresholds, scenario([bunch]), q0)
    rig.advance(0.6)  # the filter zeroes the sensor while the robot holds still at start
    rig.set(f"tool_command_{SIDE}", [1.0, 0.0])  # grasp
    rig.advance(0.5)
    rig.set(f"tool_command_{SIDE}", [1.0, 1.0])  # cut: now the bunch hangs from the tool
    rig.advance(0.8)
    # Not told of the bunch, the filter takes its weight for a downward push.
    assert rig.last("contact", 0.2).all()
    h = rig.last("wrench_W_external", 0.2).mean(axis=0)
    np.testing.assert_allclose(h[:3], [0, 0, -mass * G], atol=0.03 * mass * G)

    # Weighed offline from a static window of raw readings (numpy core)...
    rig.advance(0.2)
    kinematics = WristKinematics(robot, SIDE)
    R_WS = kinematics.poses(rig.last("joint_position_measured", 0.2).mean(axis=0))[0]
    raw = rig.last(f"wrench_S_{SIDE}", 0.2)
    added, p_S = estimate_added_mass(payload, R_WS, raw, kinematics.p_ST)
    assert added == pytest.approx(mass, rel=0.02)
    residual = add_point_mass(payload, added, p_S).compensate(R_WS, raw).mean(axis=0)
    assert np.linalg.norm(residual[:3]) < 0.03 and np.linalg.norm(residual[3:]) < 3e-3

    # ...and online by the filter when the FSM says "holding something, mass unknown".
    rig.set("payload_mass_added", [np.nan, 0.0, 0.0, 0.0])
    rig.advance(0.3)
    context = rig.filter.GetMyContextFromRoot(rig.context)
    weighed, _ = rig.filter.added_payload(context)
    assert weighed == pytest.approx(mass, rel=0.02)
    assert not rig.last("contact", 0.3).any()
    w = rig.last("wrench_S_compensated", 0.05).mean(axis=0)
    # 0.05 s of filtered samples of the 0.005 N·m noise: their mean's norm is ~2e-3 N·m.
    assert np.linalg.norm(w[:3]) < 0.03 and np.linalg.norm(w[3:]) < 4e-3, w

    # A known mass at a known point (the bunch's centre of mass, in T) compensates as well. The
    # bunch hangs plumb below T (the vine held it upright, the grip keeps that orientation),
    # while the IK left the tool up to 0.05 rad off vertical: its point in T is tilted by that.
    p_PC, _ = bunch_mass_properties(bunch)
    R_WT = R_WS @ kinematics.R_ST
    p_TC = R_WT.T @ (p_PC - P_PG)
    rig.set("payload_mass_added", [mass, *p_TC])
    rig.advance(0.1)
    w = rig.last("wrench_S_compensated", 0.05).mean(axis=0)
    # Without the fitted point, the tool's own model error (~0.3 mm of com) shows in the torque.
    assert np.linalg.norm(w[:3]) < 0.03 and np.linalg.norm(w[3:]) < 8e-3, w
    assert not rig.last("contact", 0.1).any()

    # Released over the box and forgotten: back to the tool alone.
    rig.set(f"tool_command_{SIDE}", [0.0, 0.0])
    rig.set("payload_mass_added", np.zeros(4))
    rig.advance(0.8)
    assert list(
        rig.station.diagram.GetOutputPort("bunch_status").Eval(
            rig.station.diagram.GetMyContextFromRoot(rig.context)
        )
    ) == [0, 0]
    w = rig.last("wrench_S_compensated", 0.05).mean(axis=0)
    assert np.linalg.norm(w[:3]) < 0.03 and np.linalg.norm(w[3:]) < 5e-3, w
    assert not rig.last("contact", 0.2).any()
