"""Robot kinematics in command coordinates, computed once per control tick with Drake.

:class:`RobotKinematics` owns a MultibodyPlant of the robot alone (no diagram) and turns the 19
measured joint positions into a :class:`KinematicState`: plain numpy poses and Jacobians that
the tasks in :mod:`canopies_drake.hqp.tasks` consume without knowing Drake.

Every Jacobian has 18 columns, the commanded velocities of
:mod:`canopies_drake.joint_order`: the unicycle base enters through (ẋ, ẏ, θ̇) = B(θ) (v, ω),
B(θ) = [[cos θ, 0], [sin θ, 0], [0, 1]], so a base row acts on (v, ω) directly. Spatial
Jacobians are ordered [linear; angular] (the paper's v = [ṗ; ω]), not Drake's [ω; v].

The Jacobians are assembled from the joint screws, vectorised over all points: with a_j the
joint axis and o_j a point on it (both in W), a point P downstream of joint j gets the column
a_j × (p_P − o_j) (revolute) or a_j (prismatic), and a frame's angular rows get a_j (revolute).
Drake supplies the poses; a Drake Jacobian call per point would cost ten times as much. Tests
check the result against Drake's own Jacobians and finite differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.joint_order import HEAD_JOINTS, MEASURED_JOINTS
from canopies_drake.scenarios import RobotConfig
from canopies_drake.station.servos import robot_index_map
from canopies_drake.station.sim_station import make_parser


def integrate_command(q: np.ndarray, qdot: np.ndarray, dt: float) -> np.ndarray:
    """Measured positions (19) after holding the command ``qdot`` (18) for ``dt`` seconds,
    with the base as a unicycle (explicit Euler at the current heading)."""
    q = np.array(q, float)
    yaw = q[2]
    q[0] += dt * qdot[0] * np.cos(yaw)
    q[1] += dt * qdot[0] * np.sin(yaw)
    q[2] += dt * qdot[1]
    q[3:] += dt * qdot[2:]
    return q


def skew(p: np.ndarray) -> np.ndarray:
    """[p]× such that [p]× a = p × a."""
    return np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])


@dataclass
class PointState:
    """A point's position in W (m) and its translational Jacobian (3 x 18)."""

    p_W: np.ndarray
    J_W: np.ndarray


@dataclass
class FrameState:
    """A frame's pose in W and its spatial Jacobian (6 x 18, rows [v; ω], at the frame origin)."""

    R_W: np.ndarray
    p_W: np.ndarray
    J_W: np.ndarray

    def point(self, p_F: np.ndarray) -> PointState:
        """The state of the point fixed at ``p_F`` in this frame."""
        r = self.R_W @ p_F
        return PointState(self.p_W + r, self.J_W[:3] - skew(r) @ self.J_W[3:])


@dataclass
class KinematicState:
    """Everything the tasks need about the robot at one instant (numpy only).

    Tracked points are stacked: ``p_W[i]`` and ``J_W[i]`` (3 x 18) for the point named
    ``point_names[i]``; tasks look their indices up once and gather rows in one operation.
    Frames (end effectors, wall and box frames) are in ``frames`` by name.
    """

    q: np.ndarray  # 19, measured layout
    point_names: tuple[str, ...]
    p_W: np.ndarray  # (n, 3)
    J_W: np.ndarray  # (n, 3, 18)
    frames: dict[str, FrameState]

    def point(self, name: str) -> PointState:
        i = self.point_names.index(name)
        return PointState(self.p_W[i], self.J_W[i])


class RobotKinematics:
    """Evaluates the tracked points and frames of ``robot`` at given joint positions.

    ``frames`` lists extra frames (end effectors, wall and box frames) to report with their
    spatial Jacobians; the safety points of ``robot.safety`` are always reported.

    The 18 command "joints": base v is a prismatic joint along the heading (cos θ, sin θ, 0),
    base ω the yaw revolute about W's z, then the torso and arm joints of the model.
    """

    def __init__(self, robot: RobotConfig, frames: tuple[str, ...] = ("left_tcp", "right_tcp")):
        plant = MultibodyPlant(0.0)
        (self._instance,) = make_parser(plant).AddModels(url=robot.model_url)
        plant.Finalize()
        self.plant = plant
        self._context = plant.CreateDefaultContext()
        self._iq, _ = robot_index_map(plant, self._instance, MEASURED_JOINTS)
        self._ih, _ = robot_index_map(plant, self._instance, HEAD_JOINTS)
        wall_frames = tuple(w.frame for w in robot.safety.walls)
        box_frames = tuple(o.frame for o in robot.safety.obstacles if o.kind == "box")
        self._frame_names = tuple(dict.fromkeys(frames + wall_frames + box_frames))
        frames_ = [plant.GetFrameByName(n, self._instance) for n in self._frame_names]
        points = [
            (plant.GetFrameByName(p.frame, self._instance), p.offset) for p in robot.safety.points
        ]
        self._point_names = tuple(p.name for p in robot.safety.points)
        # Joints with a pose-dependent axis: yaw (its axis is W's z, but it sits on the base),
        # torso and arms. The heading "joint" needs only the yaw.
        joints = [plant.GetJointByName(n, self._instance) for n in MEASURED_JOINTS[2:]]
        target_bodies = [f.body() for f in frames_] + [f.body() for f, _ in points]
        # Joint child bodies first, so their poses are a leading slice of the pose stack.
        bodies = {b.index(): b for b in [j.child_body() for j in joints] + target_bodies}
        self._bodies = list(bodies.values())
        slot = {index: k for k, index in enumerate(bodies)}
        self._frame_rotations = np.array(
            [f.GetFixedPoseInBodyFrame().rotation().matrix() for f in frames_]
        ).reshape(-1, 3, 3)
        self._target_slots = np.array([slot[b.index()] for b in target_bodies], dtype=int)
        self._target_offsets = np.array(
            [f.GetFixedPoseInBodyFrame().translation() for f in frames_]
            + [f.GetFixedPoseInBodyFrame() @ np.asarray(o, float) for f, o in points]
        ).reshape(-1, 3)
        # Per joint: the child body's slot and the axis and a point on it in that body.
        axes_C, points_C, joint_slots = [], [], []
        for joint in joints:
            X_CJ = joint.frame_on_child().GetFixedPoseInBodyFrame()
            revolute = joint.type_name() == "revolute"
            axis = joint.revolute_axis() if revolute else joint.translation_axis()
            axes_C.append(X_CJ.rotation().matrix() @ axis)
            points_C.append(X_CJ.translation())
            joint_slots.append(slot[joint.child_body().index()])
        self._axes_C, self._points_C = np.array(axes_C), np.array(points_C)
        assert joint_slots == list(range(len(joints)))
        self._num_joint_bodies = len(joints)
        kinds = ["prismatic"] + [j.type_name() for j in joints]
        self._prismatic = np.array([k == "prismatic" for k in kinds])
        # Which command joints move each target (the heading moves what base_x moves).
        movers = [plant.GetJointByName("base_x", self._instance)] + joints
        affected = [plant.GetBodiesKinematicallyAffectedBy([j.index()]) for j in movers]
        self._moved = np.array(
            [[b.index() in a for a in affected] for b in target_bodies], dtype=float
        )[:, None, :]  # (targets, 1, 18)
        self._prismatic_columns = np.flatnonzero(self._prismatic)
        nf = len(frames_)
        self._frame_angular = np.where(self._prismatic, 0.0, 1.0) * self._moved[:nf]

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self._frame_names

    @property
    def point_names(self) -> tuple[str, ...]:
        return self._point_names

    def compute(self, q: np.ndarray, head: np.ndarray | None = None) -> KinematicState:
        """The state at measured positions ``q`` (19) and head pan/tilt ``head`` (rad)."""
        plant, context = self.plant, self._context
        q_robot = plant.GetPositions(context, self._instance)
        q_robot[self._iq] = q
        if head is not None:
            q_robot[self._ih] = head
        plant.SetPositions(context, self._instance, q_robot)
        X = np.array([b.EvalPoseInWorld(context).GetAsMatrix4() for b in self._bodies])
        R, p = X[:, :3, :3], X[:, :3, 3]
        nj = self._num_joint_bodies
        R_joint, p_joint = R[:nj], p[:nj]
        # Axes and origins of the 18 command joints, as (3, 18) columns. (einsum costs several
        # times more than a stacked matmul at these sizes.)
        axes = np.empty((3, 18))
        axes[:, 0] = math.cos(q[2]), math.sin(q[2]), 0.0
        axes[:, 1:] = (R_joint @ self._axes_C[:, :, None])[:, :, 0].T
        origins = np.zeros((3, 18))
        origins[:, 1:] = (p_joint + (R_joint @ self._points_C[:, :, None])[:, :, 0]).T
        slots = self._target_slots
        targets = p[slots] + (R[slots] @ self._target_offsets[:, :, None])[:, :, 0]
        lever = targets[:, :, None] - origins[None]  # (n, 3, 18)
        ax, ay, az = axes
        J = np.empty_like(lever)
        J[:, 0] = ay * lever[:, 2] - az * lever[:, 1]
        J[:, 1] = az * lever[:, 0] - ax * lever[:, 2]
        J[:, 2] = ax * lever[:, 1] - ay * lever[:, 0]
        for c in self._prismatic_columns:
            J[:, :, c] = axes[:, c]
        J *= self._moved
        nf = len(self._frame_names)
        frames = {}
        if nf:
            J6 = np.concatenate((J[:nf], axes[None] * self._frame_angular), axis=1)
            R_frames = R[slots[:nf]] @ self._frame_rotations
            for k, name in enumerate(self._frame_names):
                frames[name] = FrameState(R_frames[k], targets[k], J6[k])
        return KinematicState(np.array(q, float), self._point_names, targets[nf:], J[nf:], frames)
