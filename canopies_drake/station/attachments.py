"""Bunch attachments: the vine and the gripper hold bunches through spring–dampers.

A bunch hangs from the vine by a spring–damper between its peduncle frame P and the point where
it grew (and a rotational one keeping it upright). Closing the cutter within the capture radius
of a peduncle cuts it: the vine spring is switched off for good. Closing the gripper within that
radius grasps it: a spring–damper then pulls the peduncle's grasp point G onto the tool centre
point T and holds the bunch's orientation relative to the tool as it was at the grasp. Opening
the gripper releases it. The grasp forces act on the tool body with the opposite sign, so the
wrist F/T sensor feels the bunch.

The human operator's hand pushes on each tool through ``wrench_external_W_{side}``:
[f; τ] in W (N, N·m), applied at T.

All forces are computed from the plant state at the start of each step (explicit), so the
stiffness must satisfy ω·h << 1 (ω = sqrt(k/m), h the plant step); the defaults (2000 N/m on a
0.3 kg bunch, h = 2 ms) give ω·h ≈ 0.16.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.joint_order import SIDES
from canopies_drake.station.robot_sdf import CUTTER_STROKE, FINGER_STROKE
from canopies_drake.station.vineyard import P_PG, BunchHandle

#: Closure fractions (0 open, 1 closed) at which the gripper holds and the cutter cuts.
GRIP_CLOSED = 0.8
GRIP_OPEN = 0.5
CUT_CLOSED = 0.9
# Per bunch: on_vine (1/0), held_by (0 none, 1 left, 2 right), q_TP at the grasp (w, x, y, z).
_STATE_PER_BUNCH = 6


def _rotation_error(R: RotationMatrix) -> np.ndarray:
    """Axis-angle vector of R (rad): the rotation that takes identity to R."""
    aa = R.ToAngleAxis()
    return aa.axis() * aa.angle()


class BunchAttachments(LeafSystem):
    """Vine and gripper attachments of the bunches, plus the operator's push on each tool.

    .. code-block:: yaml

        name: bunch_attachments
        input_ports:
        - body_poses
        - body_spatial_velocities
        - robot_state
        - wrench_external_W_left
        - wrench_external_W_right
        output_ports:
        - spatial_forces
        - bunch_status

    ``bunch_status`` holds, per bunch, [on_vine, held_by] (held_by 0 none, 1 left, 2 right).
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot_instance,
        bunches: list[BunchHandle],
        *,
        period: float,
        stiffness: float,
        damping: float,
        capture_radius: float,
        rotational_stiffness: float = 5.0,
        rotational_damping: float = 0.4,
    ):
        super().__init__()
        self._k, self._c = stiffness, damping
        self._kr, self._cr = rotational_stiffness, rotational_damping
        self._radius = capture_radius
        self._bunch_bodies = [
            plant.GetBodyByName(b.body_name, b.model_instance).index() for b in bunches
        ]
        self._anchors = [np.asarray(b.config.peduncle_top, float) for b in bunches]
        self._tools, self._X_ST, self._finger_q, self._cutter_q = {}, {}, {}, {}
        for side in SIDES:
            tcp = plant.GetFrameByName(f"{side}_tcp", robot_instance)
            self._tools[side] = tcp.body().index()
            self._X_ST[side] = tcp.GetFixedPoseInBodyFrame()
            finger = plant.GetJointByName(f"{side}_gripper_finger_a", robot_instance)
            cutter = plant.GetJointByName(f"{side}_cutter", robot_instance)
            # Offsets into the robot instance's position vector.
            robot_q_start = min(
                plant.get_joint(j).position_start()
                for j in plant.GetJointIndices(robot_instance)
                if plant.get_joint(j).num_positions() > 0
            )
            self._finger_q[side] = finger.position_start() - robot_q_start
            self._cutter_q[side] = cutter.position_start() - robot_q_start
        n = len(bunches)
        initial = np.tile([1.0, 0.0, 1.0, 0.0, 0.0, 0.0], n)
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        self._prev_closed = self.DeclareDiscreteState(BasicVector(np.zeros(2)))
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self._velocities = self.DeclareAbstractInputPort(
            "body_spatial_velocities", AbstractValue.Make([SpatialVelocity()])
        )
        self._robot_state = self.DeclareVectorInputPort(
            "robot_state", plant.num_multibody_states(robot_instance)
        )
        self._pushes = {
            side: self.DeclareVectorInputPort(f"wrench_external_W_{side}", 6) for side in SIDES
        }
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_forces,
        )
        self.DeclareVectorOutputPort(
            "bunch_status", 2 * n, self._calc_status, {self.discrete_state_ticket(self._state)}
        )

    def _closures(self, context):
        q = self._robot_state.Eval(context)
        grip = {s: 1.0 - q[self._finger_q[s]] / FINGER_STROKE for s in SIDES}
        cut = {s: q[self._cutter_q[s]] / CUTTER_STROKE for s in SIDES}
        return grip, cut

    def _tcp(self, poses, side) -> RigidTransform:
        return poses[int(self._tools[side])] @ self._X_ST[side]

    def _update(self, context, discrete_state):
        poses = self._poses.Eval(context)
        grip, cut = self._closures(context)
        state = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        prev = discrete_state.get_mutable_vector(self._prev_closed).get_mutable_value()
        closing = {}
        for i, side in enumerate(SIDES):
            closed = grip[side] >= GRIP_CLOSED
            closing[side] = closed and prev[i] < 0.5
            prev[i] = float(closed)
        for k, body in enumerate(self._bunch_bodies):
            s = state[k * _STATE_PER_BUNCH : (k + 1) * _STATE_PER_BUNCH]
            X_WP = poses[int(body)]
            p_WG = X_WP @ P_PG
            for i, side in enumerate(SIDES):
                X_WT = self._tcp(poses, side)
                near = np.linalg.norm(X_WT.translation() - p_WG) <= self._radius
                if near and cut[side] >= CUT_CLOSED:
                    s[0] = 0.0
                if near and closing[side] and s[1] == 0:
                    s[1] = i + 1
                    s[2:6] = (X_WT.rotation().inverse() @ X_WP.rotation()).ToQuaternion().wxyz()
                if s[1] == i + 1 and grip[side] < GRIP_OPEN:
                    s[1] = 0

    def _calc_status(self, context, output):
        s = context.get_discrete_state(self._state).value().reshape(-1, _STATE_PER_BUNCH)
        output.SetFromVector(s[:, :2].ravel())

    def _calc_forces(self, context, output):
        poses = self._poses.Eval(context)
        velocities = self._velocities.Eval(context)
        state = context.get_discrete_state(self._state).value().reshape(-1, _STATE_PER_BUNCH)
        forces = []
        for k, body in enumerate(self._bunch_bodies):
            X_WP, V_WP = poses[int(body)], velocities[int(body)]
            if state[k, 0] > 0.5:
                f = (
                    -self._k * (X_WP.translation() - self._anchors[k])
                    - self._c * V_WP.translational()
                )
                tau = -self._kr * _rotation_error(X_WP.rotation()) - self._cr * V_WP.rotational()
                forces.append(_applied(body, np.zeros(3), tau, f))
            held = int(state[k, 1])
            if held:
                side = SIDES[held - 1]
                tool = self._tools[side]
                X_WB, V_WB = poses[int(tool)], velocities[int(tool)]
                X_WT = X_WB @ self._X_ST[side]
                p_WG = X_WP @ P_PG
                R_TP = RotationMatrix(_quaternion(state[k, 2:6]))
                v_WG = V_WP.translational() + np.cross(V_WP.rotational(), p_WG - X_WP.translation())
                v_WT = V_WB.translational() + np.cross(
                    V_WB.rotational(), X_WT.translation() - X_WB.translation()
                )
                f = -self._k * (p_WG - X_WT.translation()) - self._c * (v_WG - v_WT)
                R_err = X_WP.rotation() @ (X_WT.rotation() @ R_TP).inverse()
                tau = -self._kr * _rotation_error(R_err) - self._cr * (
                    V_WP.rotational() - V_WB.rotational()
                )
                forces.append(_applied(body, P_PG, tau, f))
                # Equal and opposite on the tool, at the same world point G.
                p_BG = X_WB.inverse() @ p_WG
                forces.append(_applied(tool, p_BG, -tau, -f))
        for side in SIDES:
            push = self._pushes[side].Eval(context)
            if np.any(push):
                p_BT = self._X_ST[side].translation()
                forces.append(_applied(self._tools[side], p_BT, push[3:], push[:3]))
        output.set_value(forces)


def _quaternion(wxyz) -> Quaternion:
    q = np.asarray(wxyz, float)
    return Quaternion(q / np.linalg.norm(q))


def _applied(body_index, p_BoBq_B, torque_W, force_W) -> ExternallyAppliedSpatialForce:
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = body_index
    applied.p_BoBq_B = np.asarray(p_BoBq_B, float)
    applied.F_Bq_W = SpatialForce(np.asarray(torque_W, float), np.asarray(force_W, float))
    return applied
