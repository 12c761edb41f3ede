"""Robot kinematics in command coordinates, computed once per control tick with Drake.

:class:`RobotKinematics` reads the shared MultibodyPlant of the robot alone
(:mod:`canopies_drake.robot_model`, no diagram) and turns the 19
measured joint positions into a :class:`KinematicState`: plain numpy poses and Jacobians that
the tasks in :mod:`canopies_drake.hqp.tasks` consume without knowing Drake.

The head's pan and tilt are not commanded by the controller, but they move the head's points:
``KinematicState.J_head`` (n, 3, 2) maps the head rates to each point's velocity, so a task can
account for the head's own motion (:class:`canopies_drake.hqp.tasks.SelfCollisions`).

Every other Jacobian has 18 columns, the commanded velocities of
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

import numba
import numpy as np

from canopies_drake.joint_order import HEAD_JOINTS, MEASURED_JOINTS
from canopies_drake.robot_config import RobotConfig
from canopies_drake.robot_model import robot_model
from canopies_drake.spatial import skew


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
    #: (n, 3, 2): each point's velocity per head pan and tilt rate [m/rad]; None: not computed.
    J_head: np.ndarray | None = None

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
        model = robot_model(robot)
        plant, self._instance = model.plant, model.instance
        self.plant = plant
        self._context = plant.CreateDefaultContext()
        self._iq, _ = model.index_map(MEASURED_JOINTS)
        self._ih, _ = model.index_map(HEAD_JOINTS)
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
        # The head's pan and tilt last: columns 18 and 19 of the kernel's Jacobians (J_head).
        joints = [
            plant.GetJointByName(n, self._instance) for n in MEASURED_JOINTS[2:] + HEAD_JOINTS
        ]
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
        assert joint_slots == list(range(len(joints)))  # the kernel relies on this order
        self._num_joint_bodies = len(joints)
        kinds = ["prismatic"] + [j.type_name() for j in joints]
        self._prismatic = np.array([k == "prismatic" for k in kinds])
        # Which command joints move each target (the heading moves what base_x moves).
        movers = [plant.GetJointByName("base_x", self._instance)] + joints
        affected = [plant.GetBodiesKinematicallyAffectedBy([j.index()]) for j in movers]
        self._moved_mask = np.array([[b.index() in a for a in affected] for b in target_bodies])
        self._tree = _KinematicTree(plant, self._instance, self._bodies)
        self._q_robot = plant.GetPositions(self._context, self._instance)

    @property
    def frame_names(self) -> tuple[str, ...]:
        return self._frame_names

    @property
    def point_names(self) -> tuple[str, ...]:
        return self._point_names

    def compute(self, q: np.ndarray, head: np.ndarray | None = None) -> KinematicState:
        """The state at measured positions ``q`` (19) and head pan/tilt ``head`` (rad; None:
        both 0)."""
        q_robot = self._q_robot
        q_robot[self._iq] = q
        q_robot[self._ih] = 0.0 if head is None else head
        X = self._tree.poses(q_robot)
        nf, n = len(self._frame_names), len(self._target_slots)
        targets, J6 = np.empty((n, 3)), np.empty((n, 6, 1 + self._num_joint_bodies))
        _screw_jacobians(
            X,
            self._num_joint_bodies,
            self._axes_C,
            self._points_C,
            q[2],
            self._target_slots,
            self._target_offsets,
            self._moved_mask,
            self._prismatic,
            targets,
            J6,
        )
        frames = {}
        if nf:
            R_frames = X[self._target_slots[:nf], :3, :3] @ self._frame_rotations
            for k, name in enumerate(self._frame_names):
                frames[name] = FrameState(R_frames[k], targets[k], J6[k, :, :18].copy())
        points = J6[nf:, :3]
        return KinematicState(
            np.array(q, float),
            self._point_names,
            targets[nf:],
            np.ascontiguousarray(points[:, :, :18]),
            frames,
            np.ascontiguousarray(points[:, :, 18:]),
        )


class _KinematicTree:
    """Forward kinematics of the robot's tree in numba, from constants read off Drake once.

    Per joint, in topological order: X_WC = X_WP · X_PF · X_FM(q) · X_MC, with F and M the
    joint's frames on parent P and child C (X_MC = X_CM⁻¹) and X_FM a rotation about, or a
    translation along, the joint axis (identity for welds). A test checks the poses against
    Drake's own.
    """

    def __init__(self, plant, instance, bodies):
        world = plant.world_body().index()
        joints = [plant.get_joint(j) for j in plant.GetJointIndices(instance)]
        by_parent = {}
        for joint in joints:
            by_parent.setdefault(joint.parent_body().index(), []).append(joint)
        order, frontier = [], [world]
        while frontier:  # breadth first from the world: parents before children
            nxt = []
            for b in frontier:
                for joint in by_parent.get(b, []):
                    order.append(joint)
                    nxt.append(joint.child_body().index())
            frontier = nxt
        slot = {world: -1}
        for k, joint in enumerate(order):
            slot[joint.child_body().index()] = k
        q0 = min(j.position_start() for j in joints if j.num_positions())
        kinds = {"weld": 0, "revolute": 1, "prismatic": 2}
        self._parent = np.array([slot[j.parent_body().index()] for j in order])
        self._kind = np.array([kinds[j.type_name()] for j in order])
        self._q_index = np.array(
            [j.position_start() - q0 if j.num_positions() else 0 for j in order]
        )
        self._X_PF = np.array(
            [j.frame_on_parent().GetFixedPoseInBodyFrame().GetAsMatrix4() for j in order]
        )
        self._X_MC = np.array(
            [j.frame_on_child().GetFixedPoseInBodyFrame().inverse().GetAsMatrix4() for j in order]
        )
        self._axis = np.array(
            [
                j.revolute_axis()
                if j.type_name() == "revolute"
                else j.translation_axis()
                if j.type_name() == "prismatic"
                else np.zeros(3)
                for j in order
            ]
        )
        self._select = np.array([slot[b.index()] for b in bodies])
        self._X = np.empty((len(order), 4, 4))

    def poses(self, q_robot: np.ndarray) -> np.ndarray:
        """X_WB (4 x 4) of the selected bodies at the robot's positions ``q_robot``."""
        _forward_kinematics(
            self._parent,
            self._kind,
            self._q_index,
            self._X_PF,
            self._X_MC,
            self._axis,
            q_robot,
            self._X,
        )
        return self._X[self._select]


@numba.njit(cache=True)
def _forward_kinematics(parent, kind, q_index, X_PF, X_MC, axis, q, X):
    X_FM = np.eye(4)
    for k in range(len(parent)):
        X_FM[:] = 0.0
        X_FM[3, 3] = 1.0
        if kind[k] == 1:  # revolute: Rodrigues
            x, y, z = axis[k, 0], axis[k, 1], axis[k, 2]
            c, s = math.cos(q[q_index[k]]), math.sin(q[q_index[k]])
            t = 1.0 - c
            X_FM[0, 0], X_FM[0, 1], X_FM[0, 2] = t * x * x + c, t * x * y - s * z, t * x * z + s * y
            X_FM[1, 0], X_FM[1, 1], X_FM[1, 2] = t * x * y + s * z, t * y * y + c, t * y * z - s * x
            X_FM[2, 0], X_FM[2, 1], X_FM[2, 2] = t * x * z - s * y, t * y * z + s * x, t * z * z + c
        else:
            X_FM[0, 0] = X_FM[1, 1] = X_FM[2, 2] = 1.0
            if kind[k] == 2:  # prismatic
                d = q[q_index[k]]
                X_FM[0, 3], X_FM[1, 3], X_FM[2, 3] = axis[k, 0] * d, axis[k, 1] * d, axis[k, 2] * d
        X_WF = X_PF[k] if parent[k] < 0 else _mul4(X[parent[k]], X_PF[k])
        X[k] = _mul4(_mul4(X_WF, X_FM), X_MC[k])


@numba.njit(cache=True)
def _mul4(A, B):
    """A B for homogeneous transforms (numba's @ would need SciPy's BLAS)."""
    C = np.zeros((4, 4))
    for i in range(3):
        for j in range(4):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
        C[i, 3] += A[i, 3]
    C[3, 3] = 1.0
    return C


@numba.njit(cache=True)
def _screw_jacobians(
    X, n_joints, axes_C, points_C, yaw, slots, offsets, moved, prismatic, targets, J
):
    """Fills ``targets`` (n, 3) and ``J`` (n, 6, 1 + n_joints) from the body poses ``X``
    (b, 4, 4).

    Column 0 is the heading (prismatic along (cos yaw, sin yaw, 0)); joints 1..n_joints (the
    17 other commanded ones, then the head's) sit on the first ``n_joints`` bodies, with axis
    ``axes_C`` and a point ``points_C`` in that body.
    Column j of target t: [a_j × (p_t − o_j); a_j] (revolute) or [a_j; 0] (prismatic), zero
    where joint j does not move the target's body.
    """
    columns = 1 + n_joints
    axes = np.zeros((columns, 3))
    origins = np.zeros((columns, 3))
    axes[0, 0], axes[0, 1] = math.cos(yaw), math.sin(yaw)
    for j in range(n_joints):
        for r in range(3):
            a, o = 0.0, X[j, r, 3]
            for c in range(3):
                a += X[j, r, c] * axes_C[j, c]
                o += X[j, r, c] * points_C[j, c]
            axes[j + 1, r], origins[j + 1, r] = a, o
    for t in range(len(slots)):
        b = slots[t]
        for r in range(3):
            v = X[b, r, 3]
            for c in range(3):
                v += X[b, r, c] * offsets[t, c]
            targets[t, r] = v
        for j in range(columns):
            if not moved[t, j]:
                for r in range(6):
                    J[t, r, j] = 0.0
            elif prismatic[j]:
                for r in range(3):
                    J[t, r, j] = axes[j, r]
                    J[t, r + 3, j] = 0.0
            else:
                lx = targets[t, 0] - origins[j, 0]
                ly = targets[t, 1] - origins[j, 1]
                lz = targets[t, 2] - origins[j, 2]
                ax, ay, az = axes[j, 0], axes[j, 1], axes[j, 2]
                J[t, 0, j] = ay * lz - az * ly
                J[t, 1, j] = az * lx - ax * lz
                J[t, 2, j] = ax * ly - ay * lx
                J[t, 3, j], J[t, 4, j], J[t, 5, j] = ax, ay, az
