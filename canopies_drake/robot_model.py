"""The robot model, parsed once: the plant of the robot alone and its joint index maps.

:func:`robot_model` parses ``robot.model_url`` (package ``canopies_models`` from
``models/package.xml``) into a finalized continuous MultibodyPlant of the robot alone, once
per process and model, and every numeric-core user shares it: the control kinematics
(:class:`canopies_drake.kinematics.RobotKinematics`), the fast frame poses of the systems, the
wrist payload model, the safety audit, the hardware interface's state size. Each keeps a
context of its own; nobody changes the plant. The simulated station parses the robot again
into its own plant, beside the vineyard (:func:`make_parser` is the one parser setup).

:func:`home_positions` is the home pose in the measured layout of
:mod:`canopies_drake.joint_order`, and :meth:`RobotModel.index_map` maps named joints to their
slots in the robot instance's q and v.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

from canopies_drake.config import REPO_ROOT
from canopies_drake.joint_order import MEASURED_JOINTS
from canopies_drake.robot_config import RobotConfig

MODELS_DIR = REPO_ROOT / "models"


def make_parser(plant: MultibodyPlant) -> Parser:
    """A parser for ``plant`` that resolves ``package://canopies_models/...``."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS_DIR / "package.xml"))
    return parser


def robot_index_map(plant: MultibodyPlant, robot_instance, names) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the named single-DOF joints in the robot instance's q and v vectors."""
    joints = [plant.GetJointByName(n, robot_instance) for n in names]
    q0 = min(
        plant.get_joint(j).position_start()
        for j in plant.GetJointIndices(robot_instance)
        if plant.get_joint(j).num_positions() > 0
    )
    v0 = min(
        plant.get_joint(j).velocity_start()
        for j in plant.GetJointIndices(robot_instance)
        if plant.get_joint(j).num_velocities() > 0
    )
    return (
        np.array([j.position_start() - q0 for j in joints]),
        np.array([j.velocity_start() - v0 for j in joints]),
    )


def home_positions(robot: RobotConfig, base_pose=(0.0, 0.0, 0.0)) -> np.ndarray:
    """The 19-vector (measured layout) of the home pose at planar base pose (x, y, yaw)."""
    q = np.array([robot.home.get(name, 0.0) for name in MEASURED_JOINTS])
    q[:3] = base_pose
    return q


@dataclass(frozen=True)
class RobotModel:
    """The finalized plant of the robot alone (time step 0) and its model instance."""

    plant: MultibodyPlant
    instance: ModelInstanceIndex

    def index_map(self, names) -> tuple[np.ndarray, np.ndarray]:
        """:func:`robot_index_map` of this model."""
        return robot_index_map(self.plant, self.instance, names)


@functools.cache
def _parse(model_url: str) -> RobotModel:
    plant = MultibodyPlant(0.0)
    (instance,) = make_parser(plant).AddModels(url=model_url)
    plant.Finalize()
    return RobotModel(plant, instance)


def robot_model(robot: RobotConfig) -> RobotModel:
    """The shared model of ``robot`` (parsed on first use in this process)."""
    return _parse(robot.model_url)
