"""Bunch attachments: the vine and the gripper hold bunches through spring–dampers.

A bunch hangs from the vine by a spring–damper that holds it where it grew, upright. Closing the
cutter within the capture radius of its peduncle's grasp point G cuts it: the vine spring is off
for good. Closing the gripper within that radius grasps it: a spring–damper then pulls G onto the
tool centre point T and holds the bunch's orientation relative to the tool as it was when the
jaws closed. Opening the gripper releases it. The grasp forces act on the tool with the opposite
sign at the same point, so the wrist F/T sensor feels the bunch (its weight, at rest).

Both springs act at the bunch's centre of mass, so translation and rotation decouple and the
gains follow from a chosen natural frequency: k = m ω², c = 2 ζ m ω (and I ω², 2 ζ I ω for the
rotation, with the smallest central moment I). The forces are computed from the state at the
start of each plant step (explicit), so ω h must stay well below 1 (h the step): the default
ω = 60 rad/s gives ω h = 0.12 at h = 2 ms and a gravity sag g/ω² ≈ 3 mm.

The human operator's hand pushes on each tool through ``wrench_external_W_{side}``:
[f; τ] in W (N, N·m), applied at T.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.joint_order import SIDES
from canopies_drake.station.robot_sdf import CUTTER_STROKE, FINGER_STROKE
from canopies_drake.station.vineyard import P_PG, BunchHandle, bunch_mass_properties

#: Closure fractions (0 open, 1 closed) at which the gripper holds and the cutter cuts.
GRIP_CLOSED = 0.8
GRIP_OPEN = 0.5
CUT_CLOSED = 0.9
#: How often cuts, grasps and releases are detected [s]; the jaws take ~0.1 s to close.
DETECTION_PERIOD = 0.01
# Per bunch: on_vine (1/0), held_by (0 none, 1 left, 2 right), R_TP at the grasp (w, x, y, z).
_STATE_PER_BUNCH = 6


class BunchAttachments(LeafSystem):
    """Vine and gripper attachments of the bunches, plus the operator's push on each tool.

    .. code-block:: yaml

        name: bunch_attachments
        input_ports:
        - plant_state
        - wrench_external_W_left
        - wrench_external_W_right
        output_ports:
        - spatial_forces
        - bunch_status

    ``bunch_status`` holds, per bunch, [on_vine, held_by] (held_by 0 none, 1 left, 2 right).
    Bunch poses come straight from their free-body states; the tools' poses, needed only while
    detecting or holding, from the system's own plant context.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot_instance,
        bunches: list[BunchHandle],
        *,
        natural_frequency: float,
        capture_radius: float,
        damping_ratio: float = 0.7,
    ):
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._omega, self._zeta = natural_frequency, damping_ratio
        self._radius = capture_radius
        bodies = [plant.GetBodyByName(b.body_name, b.model_instance) for b in bunches]
        self._bunch_bodies = [b.index() for b in bodies]
        nq = plant.num_positions()
        # Free-body state: q = [w x y z, p_W], v = [ω_W, v_W] (Drake's quaternion floating joint).
        self._iq = [b.floating_positions_start() for b in bodies]
        self._iv = [nq + b.floating_velocities_start_in_v() for b in bodies]
        self._anchors = [np.asarray(b.config.peduncle_top, float) for b in bunches]
        self._mass = [b.config.mass for b in bunches]
        props = [bunch_mass_properties(b.config) for b in bunches]
        self._p_PC = [p for p, _ in props]
        self._inertia = [i for _, i in props]
        self._tools, self._R_BT, self._p_BT = {}, {}, {}
        for side in SIDES:
            tcp = plant.GetFrameByName(f"{side}_tcp", robot_instance)
            self._tools[side] = tcp.body()
            X_BT = tcp.GetFixedPoseInBodyFrame()
            self._R_BT[side], self._p_BT[side] = X_BT.rotation().matrix(), X_BT.translation()
        self._finger_q = {
            s: plant.GetJointByName(f"{s}_gripper_finger_a", robot_instance).position_start()
            for s in SIDES
        }
        self._cutter_q = {
            s: plant.GetJointByName(f"{s}_cutter", robot_instance).position_start() for s in SIDES
        }
        n = len(bunches)
        initial = np.tile([1.0, 0.0, 1.0, 0.0, 0.0, 0.0], n)
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        self._prev_closed = self.DeclareDiscreteState(BasicVector(np.zeros(2)))
        self._plant_state = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._pushes = {
            side: self.DeclareVectorInputPort(f"wrench_external_W_{side}", 6) for side in SIDES
        }
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(DETECTION_PERIOD, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "spatial_forces",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_forces,
        )
        self.DeclareVectorOutputPort(
            "bunch_status", 2 * n, self._calc_status, {self.discrete_state_ticket(self._state)}
        )

    def _closures(self, x):
        grip = {s: 1.0 - x[self._finger_q[s]] / FINGER_STROKE for s in SIDES}
        cut = {s: x[self._cutter_q[s]] / CUTTER_STROKE for s in SIDES}
        return grip, cut

    def _bunch(self, x, k):
        """(R_WP, p_WP, ω_WP, v_WP) of bunch k from the plant state x."""
        iq, iv = self._iq[k], self._iv[k]
        return _matrix(x[iq : iq + 4]), x[iq + 4 : iq + 7], x[iv : iv + 3], x[iv + 3 : iv + 6]

    def _tool(self, x, side, with_velocity=False):
        """(R_WB, p_WB[, ω_WB, v_WB]) of ``side``'s tool body, by kinematics on the plant."""
        plant, context = self._plant, self._plant_context
        plant.SetPositionsAndVelocities(context, x)
        X_WB = self._tools[side].EvalPoseInWorld(context)
        out = (X_WB.rotation().matrix(), X_WB.translation())
        if with_velocity:
            V_WB = self._tools[side].EvalSpatialVelocityInWorld(context)
            out += (V_WB.rotational(), V_WB.translational())
        return out

    def _initialize(self, context, discrete_state):
        grip, _ = self._closures(self._plant_state.Eval(context))
        prev = discrete_state.get_mutable_vector(self._prev_closed).get_mutable_value()
        prev[:] = [float(grip[s] >= GRIP_CLOSED) for s in SIDES]

    def _update(self, context, discrete_state):
        x = self._plant_state.Eval(context)
        grip, cut = self._closures(x)
        state = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        prev = discrete_state.get_mutable_vector(self._prev_closed).get_mutable_value()
        closing = {}
        for i, side in enumerate(SIDES):
            closed = grip[side] >= GRIP_CLOSED
            closing[side] = closed and prev[i] < 0.5
            prev[i] = float(closed)
        tcps = {}
        for side in SIDES:
            R_WB, p_WB = self._tool(x, side)
            tcps[side] = (R_WB @ self._R_BT[side], p_WB + R_WB @ self._p_BT[side])
        for k in range(len(self._bunch_bodies)):
            s = state[k * _STATE_PER_BUNCH : (k + 1) * _STATE_PER_BUNCH]
            R_WP, p_WP, _, _ = self._bunch(x, k)
            p_WG = p_WP + R_WP @ P_PG
            for i, side in enumerate(SIDES):
                R_WT, p_WT = tcps[side]
                near = np.linalg.norm(p_WT - p_WG) <= self._radius
                if near and cut[side] >= CUT_CLOSED:
                    s[0] = 0.0
                if near and closing[side] and s[1] == 0:
                    s[1] = i + 1
                    s[2:6] = RotationMatrix(R_WT.T @ R_WP).ToQuaternion().wxyz()
                if s[1] == i + 1 and grip[side] < GRIP_OPEN:
                    s[1] = 0

    def _calc_status(self, context, output):
        s = context.get_discrete_state(self._state).value().reshape(-1, _STATE_PER_BUNCH)
        output.SetFromVector(s[:, :2].ravel())

    def _gains(self, k):
        m, i, w, z = self._mass[k], self._inertia[k], self._omega, self._zeta
        return m * w * w, 2 * z * m * w, i * w * w, 2 * z * i * w

    def _calc_forces(self, context, output):
        # Plain numpy on 3-vectors: this runs every plant step, where pydrake's operators and
        # np.cross cost more than the arithmetic.
        x = self._plant_state.Eval(context)
        state = context.get_discrete_state(self._state).value().reshape(-1, _STATE_PER_BUNCH)
        forces = []
        for k, body in enumerate(self._bunch_bodies):
            on_vine, held = state[k, 0] > 0.5, int(state[k, 1])
            if not (on_vine or held):
                continue
            R_WP, p_WP, w_WP, v_WP = self._bunch(x, k)
            p_PC = self._p_PC[k]
            p_WC = p_WP + R_WP @ p_PC
            v_WC = v_WP + _cross(w_WP, R_WP @ p_PC)
            kp, kd, kr, cr = self._gains(k)
            if on_vine:  # upright, where it grew
                f = -kp * (p_WC - (self._anchors[k] + p_PC)) - kd * v_WC
                tau = -kr * _rotation_vector(R_WP) - cr * w_WP
                forces.append(_applied(body, p_PC, tau, f))
            if held:
                side = SIDES[held - 1]
                R_WB, p_WB, w_WB, v_WB = self._tool(x, side, with_velocity=True)
                R_WT = R_WB @ self._R_BT[side]
                p_WT = p_WB + R_WB @ self._p_BT[side]
                # Desired pose of P: G on T, orientation relative to T as at the grasp.
                R_WP_des = R_WT @ _matrix(state[k, 2:6])
                p_WC_des = p_WT + R_WP_des @ (p_PC - P_PG)
                v_W_des = v_WB + _cross(w_WB, p_WC_des - p_WB)
                f = -kp * (p_WC - p_WC_des) - kd * (v_WC - v_W_des)
                tau = -kr * _rotation_vector(R_WP @ R_WP_des.T) - cr * (w_WP - w_WB)
                forces.append(_applied(body, p_PC, tau, f))
                # Equal and opposite on the tool, at the same world point.
                forces.append(_applied(self._tools[side].index(), R_WB.T @ (p_WC - p_WB), -tau, -f))
        for side in SIDES:
            push = self._pushes[side].Eval(context)
            if np.any(push):
                forces.append(
                    _applied(self._tools[side].index(), self._p_BT[side], push[3:], push[:3])
                )
        output.set_value(forces)


def _cross(a, b) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis times angle (rad) of rotation matrix R; exact below π, well defined near 0."""
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    s = np.linalg.norm(w)
    if s < 1e-9:
        return w
    return w * (np.arctan2(s, 0.5 * (np.trace(R) - 1.0)) / s)


def _matrix(wxyz) -> np.ndarray:
    q = np.asarray(wxyz, float)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q))).matrix()


def _applied(body_index, p_BoBq_B, torque_W, force_W) -> ExternallyAppliedSpatialForce:
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = body_index
    applied.p_BoBq_B = np.asarray(p_BoBq_B, float)
    applied.F_Bq_W = SpatialForce(np.asarray(torque_W, float), np.asarray(force_W, float))
    return applied
