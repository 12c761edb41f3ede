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

import math

import numba
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem, ValueProducer

from canopies_drake.joint_order import MEASURED_JOINTS, SIDES
from canopies_drake.robot_model import robot_model
from canopies_drake.scenarios import RobotConfig
from canopies_drake.spatial import rotation_to_quaternion

_WELD, _REVOLUTE, _PRISMATIC = 0, 1, 2


class FramePoses:
    """Poses in W (4 x 4) of named frames of the robot at the 19 measured joint positions (head
    and tools at zero), for callers that need a few poses at a high rate and no Jacobians.

    Per frame, the joints from the world to the frame's body are multiplied out in one numba
    kernel, X_WB = Π X_PF · X_FM(q) · X_MC over the chain (F and M the joint's frames on parent
    P and child C), then X_WF = X_WB · X_BF; the constants are read off a MultibodyPlant of the
    robot alone, as :class:`canopies_drake.kinematics.RobotKinematics` does for the whole tree.
    """

    def __init__(self, robot: RobotConfig, frames: tuple[str, ...]):
        model = robot_model(robot)
        plant, instance = model.plant, model.instance
        self.plant = plant
        self.frame_names = tuple(frames)
        self._iq, _ = model.index_map(MEASURED_JOINTS)
        self._q_robot = plant.GetPositions(plant.CreateDefaultContext(), instance)
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(instance)]
        inboard = {j.child_body().index(): j for j in joints}
        q0 = min(j.position_start() for j in joints if j.num_positions())
        kinds = {"weld": _WELD, "revolute": _REVOLUTE, "prismatic": _PRISMATIC}
        world = plant.world_body().index()
        self._chains = []
        for name in self.frame_names:
            frame = plant.GetFrameByName(name, instance)
            chain, body = [], frame.body().index()
            while body != world:
                chain.append(inboard[body])
                body = inboard[body].parent_body().index()
            chain.reverse()
            self._chains.append(
                (
                    np.array([kinds[j.type_name()] for j in chain]),
                    np.array([j.position_start() - q0 if j.num_positions() else 0 for j in chain]),
                    np.array(
                        [
                            j.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4()
                            for j in chain
                        ]
                    ),
                    np.array(
                        [
                            j.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix4()
                            for j in chain
                        ]
                    ),
                    np.array([_axis(j) for j in chain]),
                    frame.GetFixedPoseInBodyFrame().GetAsMatrix4(),
                )
            )

    def poses(self, q: np.ndarray) -> np.ndarray:
        """X_WF (n x 4 x 4) of the frames, in ``frame_names`` order, at measured ``q`` (19)."""
        self._q_robot[self._iq] = q
        out = np.empty((len(self._chains), 4, 4))
        for k, (kind, q_index, X_PF, X_MC, axis, X_BF) in enumerate(self._chains):
            _chain_pose(kind, q_index, X_PF, X_MC, axis, X_BF, self._q_robot, out[k])
        return out


def _axis(joint) -> np.ndarray:
    if joint.type_name() == "revolute":
        return joint.revolute_axis()
    if joint.type_name() == "prismatic":
        return joint.translation_axis()
    return np.zeros(3)


@numba.njit(cache=True)
def _chain_pose(kind, q_index, X_PF, X_MC, axis, X_BF, q, out):
    """out = X_WF: the chain's joint transforms in order from the world, then X_BF."""
    X = np.eye(4)
    M = np.empty((4, 4))
    for k in range(len(kind)):
        _mul_into(X, X_PF[k], M)
        if kind[k] == _REVOLUTE:  # X = M · R(axis, q), Rodrigues
            x, y, z = axis[k, 0], axis[k, 1], axis[k, 2]
            c, s = math.cos(q[q_index[k]]), math.sin(q[q_index[k]])
            t = 1.0 - c
            R = np.empty((3, 3))
            R[0, 0], R[0, 1], R[0, 2] = t * x * x + c, t * x * y - s * z, t * x * z + s * y
            R[1, 0], R[1, 1], R[1, 2] = t * x * y + s * z, t * y * y + c, t * y * z - s * x
            R[2, 0], R[2, 1], R[2, 2] = t * x * z - s * y, t * y * z + s * x, t * z * z + c
            for i in range(3):
                for j in range(3):
                    X[i, j] = M[i, 0] * R[0, j] + M[i, 1] * R[1, j] + M[i, 2] * R[2, j]
                X[i, 3] = M[i, 3]
        else:  # X = M · (translation along the axis, prismatic; identity, weld)
            d = q[q_index[k]] if kind[k] == _PRISMATIC else 0.0
            for i in range(3):
                for j in range(3):
                    X[i, j] = M[i, j]
                X[i, 3] = M[i, 0] * (axis[k, 0] * d) + M[i, 1] * (axis[k, 1] * d)
                X[i, 3] += M[i, 2] * (axis[k, 2] * d)
                X[i, 3] += M[i, 3]
        _mul_into(X, X_MC[k], M)
        X[:3] = M[:3]
    _mul_into(X, X_BF, out)


@numba.njit(cache=True)
def _mul_into(A, B, out):
    """out = A B for homogeneous transforms (out must not be A or B)."""
    for i in range(3):
        for j in range(4):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
        out[i, 3] += A[i, 3]
    out[3, 0], out[3, 1], out[3, 2], out[3, 3] = 0.0, 0.0, 0.0, 1.0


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
