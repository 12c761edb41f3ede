"""The robot model: joint order, Table 1 limits, masses and the frames the controller uses."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.joint_order import (
    ARM_JOINTS,
    COMMANDED_VELOCITIES,
    MEASURED_JOINTS,
    SIDES,
    arm_slice,
)
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import make_parser
from canopies_drake.station.robot_sdf import MODEL_PATH, robot_sdf


@pytest.fixture(scope="module")
def plant():
    plant = MultibodyPlant(0.002)
    (robot,) = make_parser(plant).AddModels(url=load_robot_config().model_url)
    plant.Finalize()
    return plant


def test_committed_model_matches_its_generator():
    assert MODEL_PATH.read_text() == robot_sdf(), "run python -m canopies_drake.station.robot_sdf"


def test_joint_orders():
    assert len(COMMANDED_VELOCITIES) == 18 and len(MEASURED_JOINTS) == 19
    assert COMMANDED_VELOCITIES[:4] == ("base_v", "base_omega", "torso_yaw", "torso_lift")
    assert MEASURED_JOINTS[:5] == ("base_x", "base_y", "base_yaw", "torso_yaw", "torso_lift")
    assert COMMANDED_VELOCITIES[arm_slice("right")] == ARM_JOINTS["right"]
    assert MEASURED_JOINTS[arm_slice("left", "measured")] == ARM_JOINTS["left"]


def test_controller_limits_lie_within_the_hardware_limits(plant):
    """robot.yaml (Table 1) is what the controller enforces; the model is the hardware. They
    agree except the lift, which travels 0.35 m (PAL) while Table 1 allows 0.30 m."""
    robot = load_robot_config()
    for limit in robot.joints:
        joint = plant.GetJointByName(limit.name)
        hardware = [joint.position_lower_limits()[0], joint.position_upper_limits()[0]]
        if limit.name == "torso_lift":
            assert hardware == pytest.approx([0.0, 0.35])
        else:
            assert hardware == pytest.approx(limit.position)
        assert [joint.velocity_lower_limits()[0], joint.velocity_upper_limits()[0]] == (
            pytest.approx(limit.velocity)
        )
    for name in ("base_x", "base_y"):
        assert plant.GetJointByName(name).type_name() == "prismatic"
    assert plant.GetJointByName("base_yaw").type_name() == "revolute"
    assert plant.GetJointByName("torso_lift").type_name() == "prismatic"


def test_every_commanded_joint_and_tool_joint_is_actuated(plant):
    actuated = {plant.get_joint_actuator(i).joint().name() for i in plant.GetJointActuatorIndices()}
    expected = set(MEASURED_JOINTS) | {"head_pan", "head_tilt"}
    for side in SIDES:
        expected |= {f"{side}_gripper_finger_a", f"{side}_gripper_finger_b", f"{side}_cutter"}
    assert actuated == expected
    # Geared joints carry reflected rotor inertia (it keeps the stiff servos well conditioned);
    # the base joints are driven through the heavy chassis itself.
    for i in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(i)
        if not actuator.joint().name().startswith("base_"):
            assert actuator.default_reflected_inertia() > 0


def test_masses_and_frames(plant):
    context = plant.CreateDefaultContext()
    tool_bodies = [
        "left_tool_link",
        "left_gripper_finger_a_link",
        "left_gripper_finger_b_link",
        "left_cutter_link",
    ]
    tool_mass = sum(plant.GetBodyByName(b).default_mass() for b in tool_bodies)
    assert tool_mass == pytest.approx(0.65)
    arm = [plant.GetBodyByName(f"left_arm_{i}_link").default_mass() for i in range(1, 8)]
    assert arm == pytest.approx([1.121, 1.044, 1.162, 1.044, 0.872, 0.708, 0.102])
    assert 150 < plant.CalcTotalMass(context) < 250
    for name in ["head_camera_optical", "torso_box_frame", "head_sphere_frame"] + [
        f"{s}_{f}"
        for s in SIDES
        for f in ["tcp", "wrist_camera_optical", "cp_1", "cp_2", "cp_3", "cp_4", "cp_5"]
    ]:
        plant.GetFrameByName(name)
    assert plant.GetJointByName("left_wrist_ft_joint").type_name() == "weld"


def test_arms_are_mirror_images(plant):
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-1, 1, 7)
        for side in SIDES:
            for i, name in enumerate(ARM_JOINTS[side]):
                plant.GetJointByName(name).set_angle(context, q[i])
        left = plant.GetFrameByName("left_tcp").CalcPoseInWorld(context).translation()
        right = plant.GetFrameByName("right_tcp").CalcPoseInWorld(context).translation()
        assert right == pytest.approx(left * [1, -1, 1], abs=1e-9)


def test_home_pose_tools_in_front_above_the_box(plant):
    robot = load_robot_config()
    context = plant.CreateDefaultContext()
    for name, value in robot.home.items():
        plant.GetJointByName(name).set_default_positions([value])
    context = plant.CreateDefaultContext()
    for side, sign in (("left", 1), ("right", -1)):
        X = plant.GetFrameByName(f"{side}_tcp").CalcPoseInWorld(context)
        x, y, z = X.translation()
        assert 0.3 < x < 0.7 and 0.9 < z < 1.3 and sign * y > 0.1
        assert X.rotation().matrix()[0, 2] > 0.9  # approach axis points forward
