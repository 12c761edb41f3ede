"""Measured end-effector poses from the measured joints, for the FSM, the trajectory generator
and the operator (the hardware reports joints, not poses).

.. code-block:: yaml

    name: end_effector_poses
    input_ports:
    - joint_position_measured     # 19
    output_ports:
    - X_WE_measured_left          # RigidTransform of left_tcp in W
    - X_WE_measured_right
    - pose_measured_left          # 7: p_W (m), quaternion wxyz
    - pose_measured_right

The poses come from :class:`FramePoses` once per joint measurement (a cache entry that all four
outputs read).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from canopies_drake.joint_order import MEASURED_JOINTS, SIDES
from canopies_drake.robot_config import RobotConfig
from canopies_drake.robot_model import robot_model
from canopies_drake.spatial import rotation_to_quaternion


class FramePoses:
    """Poses in W (4 x 4) of named frames of the robot at the 19 measured joint positions (head
    and tools at zero), for callers that need a few poses at a high rate and no Jacobians:
    Drake's own kinematics on the shared robot model (:mod:`canopies_drake.robot_model`), in a
    context of its own. (A hand-written chain product in numba took 10.8 µs for two frames
    against Drake's 17.2 µs here: ~0.6 % of a harvest's CPU time, not worth a second forward
    kinematics beside :mod:`canopies_drake.kinematics`.)"""

    def __init__(self, robot: RobotConfig, frames: tuple[str, ...]):
        model = robot_model(robot)
        self.plant, self._instance = model.plant, model.instance
        self.frame_names = tuple(frames)
        self._context = self.plant.CreateDefaultContext()
        self._iq, _ = model.index_map(MEASURED_JOINTS)
        self._q_robot = self.plant.GetPositions(self._context, self._instance)
        self._frames = [self.plant.GetFrameByName(n, self._instance) for n in self.frame_names]

    def poses(self, q: np.ndarray) -> np.ndarray:
        """X_WF (n x 4 x 4) of the frames, in ``frame_names`` order, at measured ``q`` (19)."""
        self._q_robot[self._iq] = q
        self.plant.SetPositions(self._context, self._instance, self._q_robot)
        return np.array([f.CalcPoseInWorld(self._context).GetAsMatrix4() for f in self._frames])


class EndEffectorPoses(LeafSystem):
    def __init__(self, robot: RobotConfig):
        super().__init__()
        self._poses = FramePoses(robot, tuple(f"{side}_tcp" for side in SIDES))
        self._q = self.DeclareVectorInputPort("joint_position_measured", 19)
        self._frames = self.DeclareCacheEntry(
            "tcp_poses",
            ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros((len(SIDES), 4, 4))),
                calc=lambda context, value: value.set_value(
                    self._poses.poses(self._q.Eval(context))
                ),
            ),
            {self.input_port_ticket(self._q.get_index())},
        )
        ticket = {self.cache_entry_ticket(self._frames.cache_index())}
        for i, side in enumerate(SIDES):
            self.DeclareAbstractOutputPort(
                f"X_WE_measured_{side}",
                lambda: AbstractValue.Make(RigidTransform()),
                lambda context, out, i=i: out.set_value(self._pose(context, i)),
                ticket,
            )
            self.DeclareVectorOutputPort(
                f"pose_measured_{side}",
                7,
                lambda context, out, i=i: out.SetFromVector(self._vector(context, i)),
                ticket,
            )

    def _pose(self, context, i) -> RigidTransform:
        X = self._frames.Eval(context)[i]
        return RigidTransform(RotationMatrix(X[:3, :3]), X[:3, 3])

    def _vector(self, context, i) -> np.ndarray:
        X = self._frames.Eval(context)[i]
        return np.concatenate((X[:3, 3], rotation_to_quaternion(X[:3, :3])))
