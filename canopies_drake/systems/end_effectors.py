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
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from canopies_drake.hqp.tasks import rotation_to_quaternion
from canopies_drake.joint_order import SIDES
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.scenarios import RobotConfig


class EndEffectorPoses(LeafSystem):
    def __init__(self, robot: RobotConfig):
        super().__init__()
        self._kinematics = RobotKinematics(robot)
        self._q = self.DeclareVectorInputPort("joint_position_measured", 19)
        for side in SIDES:
            self.DeclareAbstractOutputPort(
                f"X_WE_measured_{side}",
                lambda: AbstractValue.Make(RigidTransform()),
                lambda context, out, side=side: out.set_value(self._pose(context, side)),
            )
            self.DeclareVectorOutputPort(
                f"pose_measured_{side}",
                7,
                lambda context, out, side=side: out.SetFromVector(self._vector(context, side)),
            )

    def _frame(self, context, side):
        return self._kinematics.compute(self._q.Eval(context)).frames[f"{side}_tcp"]

    def _pose(self, context, side) -> RigidTransform:
        F = self._frame(context, side)
        return RigidTransform(RotationMatrix(F.R_W), F.p_W)

    def _vector(self, context, side) -> np.ndarray:
        F = self._frame(context, side)
        return np.concatenate((F.p_W, rotation_to_quaternion(F.R_W)))
