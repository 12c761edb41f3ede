"""The robot model is parsed once per process and shared by every numeric-core user."""

import numpy as np

from canopies_drake.controller_config import load_controller_config
from canopies_drake.joint_order import HEAD_JOINTS, MEASURED_JOINTS
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions, robot_model
from canopies_drake.safety_audit import SafetyAudit
from canopies_drake.systems.end_effectors import FramePoses


def test_every_user_shares_one_parse():
    robot = load_robot_config()
    model = robot_model(robot)
    assert robot_model(load_robot_config()) is model  # a fresh config of the same model
    assert RobotKinematics(robot).plant is model.plant
    assert FramePoses(robot, ("left_tcp",)).plant is model.plant
    assert SafetyAudit(robot, load_controller_config())._plant is model.plant
    assert model.plant.is_finalized() and model.plant.time_step() == 0.0


def test_index_maps_put_each_named_joint_where_drake_has_it():
    robot = load_robot_config()
    model = robot_model(robot)
    context = model.plant.CreateDefaultContext()
    iq, iv = model.index_map(MEASURED_JOINTS + HEAD_JOINTS)
    q = model.plant.GetPositions(context, model.instance)
    q[iq] = np.arange(1, len(iq) + 1) * 0.01
    model.plant.SetPositions(context, model.instance, q)
    for k, name in enumerate(MEASURED_JOINTS + HEAD_JOINTS):
        joint = model.plant.GetJointByName(name, model.instance)
        assert joint.GetOnePosition(context) == (k + 1) * 0.01, name
    assert len(set(iv)) == len(iv)
    np.testing.assert_array_equal(home_positions(robot, (1.0, 2.0, 0.5))[:3], [1.0, 2.0, 0.5])


def test_frame_poses_are_drakes():
    """FramePoses (the systems' fast poses) against the station's own plant at random q."""
    from canopies_drake.robot_model import robot_index_map
    from canopies_drake.scenarios import load_scenario
    from canopies_drake.station.sim_station import make_simulated_station

    robot = load_robot_config()
    station = make_simulated_station(load_scenario("home_pose"), robot)
    plant, instance = station.plant, station.robot
    context = plant.CreateDefaultContext()
    iq, _ = robot_index_map(plant, instance, MEASURED_JOINTS)
    poses = FramePoses(robot, ("left_tcp", "right_tool_link"))
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = home_positions(robot) + rng.normal(scale=0.2, size=19)
        q_robot = plant.GetPositions(context, instance)
        q_robot[iq] = q
        plant.SetPositions(context, instance, q_robot)
        for X, name in zip(poses.poses(q), poses.frame_names, strict=True):
            expected = plant.GetFrameByName(name, instance).CalcPoseInWorld(context)
            np.testing.assert_allclose(X, expected.GetAsMatrix4(), atol=1e-12)
