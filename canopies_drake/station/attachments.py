"""Bunch attachments: the vine and the gripper hold bunches through spring–dampers.

A bunch hangs from the vine by a spring–damper that holds it where it grew, upright. Closing the
cutter within the capture radius of its peduncle's grasp point G cuts it: the vine spring is off
for good. Closing the gripper within that radius grasps it: a spring–damper then pulls G onto the
tool centre point T and holds the bunch's orientation relative to the tool as it was when the
jaws closed. Opening the gripper releases it. The grasp forces act on the tool with the opposite
sign at the same point, so the wrist F/T sensor feels the bunch (its weight, at rest).

Both springs act at the bunch's centre of mass, so translation and rotation decouple and the
gains follow from a chosen natural frequency: k = m ω², c = 2 ζ m ω (and I ω², 2 ζ I ω for the
rotation, with the smallest central moment I). The plant applies the wrench over its whole step
h, so the wrench is the spring–damper's at the end of the step (backward Euler, the "stable PD"
of Tan, Liu and Turk, 2011), linearised about the bunch alone: with e the error, ė its rate and
a the bunch's other acceleration (gravity for the translation, none for the rotation),

    ė⁺ = (ė + h a − h ω² e) / (1 + 2 ζ ω h + ω² h²),     F = −k e − (k h + c) ė⁺,

which is the explicit −k e − c ė at h → 0, keeps the static sag g/ω² (≈ 3 mm at the default
ω = 60 rad/s), and is stable at any ω h, where an explicit spring needs ω h well below 1. The
configuration still keeps ω h <= 1, so that a spring period spans at least 2π steps. The
wrenches run at every plant step, so they are numba kernels on the plant state.

The human operator's hand pushes on each tool through ``wrench_external_W_{side}``:
[f; τ] in W (N, N·m), applied at T.
"""

from __future__ import annotations

import numba
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RotationMatrix
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce, MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.bunch_geometry import P_PG, bunch_mass_properties
from canopies_drake.joint_order import SIDES
from canopies_drake.spatial import (
    cross3_nb,
    mm3_nb,
    mv3_nb,
    quaternion_to_rotation_nb,
    rotation_vector_nb,
)
from canopies_drake.station.robot_sdf import CUTTER_STROKE, FINGER_STROKE
from canopies_drake.station.vineyard import BunchHandle

#: Closure fractions (0 open, 1 closed) at which the gripper holds and the cutter cuts.
GRIP_CLOSED = 0.8
GRIP_OPEN = 0.5
CUT_CLOSED = 0.9
#: How often cuts, grasps and releases are detected [s]; the jaws take ~0.1 s to close.
DETECTION_PERIOD = 0.01
# Discrete state: per bunch [on_vine (1/0), held_by (0 none, 1 left, 2 right)] (the
# bunch_status output as is) and, in a group of its own, R_TP at the grasp (w, x, y, z).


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
        time_step: float,
        damping_ratio: float = 0.7,
    ):
        super().__init__()
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self._radius = capture_radius
        bodies = [plant.GetBodyByName(b.body_name, b.model_instance) for b in bunches]
        self._bunch_bodies = [b.index() for b in bodies]
        nq = plant.num_positions()
        # Free-body state: q = [w x y z, p_W], v = [ω_W, v_W] (Drake's quaternion floating joint).
        self._iq = [b.floating_positions_start() for b in bodies]
        self._iv = [nq + b.floating_velocities_start_in_v() for b in bodies]
        self._anchors = [np.asarray(b.config.peduncle_top, float) for b in bunches]
        props = [bunch_mass_properties(b.config) for b in bunches]
        self._p_PC = [p for p, _ in props]
        w, z, h = natural_frequency, damping_ratio, time_step
        # Per bunch: (k, c) of the translation, (k, c) of the rotation.
        self._gains = [
            (b.config.mass * w * w, 2 * z * b.config.mass * w, i * w * w, 2 * z * i * w)
            for b, (_, i) in zip(bunches, props, strict=True)
        ]
        # [h, ω², 1 / (1 + 2 ζ ω h + ω² h²), gravity (3)] of the end-of-step rates.
        self._step = np.array(
            [h, w * w, 1.0 / (1.0 + 2 * z * w * h + w * w * h * h)]
            + list(plant.gravity_field().gravity_vector())
        )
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
        tool_bodies = {side: self._tools[side].index() for side in SIDES}
        on_bunches = list(zip(self._bunch_bodies, self._p_PC, strict=True))
        self._vine_applied = [_applied(b, p) for b, p in on_bunches]
        self._grasp_applied = [_applied(b, p) for b, p in on_bunches]
        self._tool_applied = {
            side: [_applied(tool_bodies[side], np.zeros(3)) for _ in bunches] for side in SIDES
        }
        self._push_applied = {side: _applied(tool_bodies[side], self._p_BT[side]) for side in SIDES}
        n = len(bunches)
        self._status = self.DeclareDiscreteState(BasicVector(np.tile([1.0, 0.0], n)))
        self._grasp = self.DeclareDiscreteState(BasicVector(np.tile([1.0, 0.0, 0.0, 0.0], n)))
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
        self.DeclareStateOutputPort("bunch_status", self._status)

    def _closures(self, x):
        grip = {s: 1.0 - x[self._finger_q[s]] / FINGER_STROKE for s in SIDES}
        cut = {s: x[self._cutter_q[s]] / CUTTER_STROKE for s in SIDES}
        return grip, cut

    def _bunch_pose(self, x, k):
        """(R_WP, p_WP) of bunch k from the plant state x."""
        iq = self._iq[k]
        return _matrix(x[iq : iq + 4]), x[iq + 4 : iq + 7]

    def _tool(self, side, with_velocity=False):
        """(R_WB, p_WB[, ω_WB, v_WB]) of ``side``'s tool body, by kinematics on the plant
        context (set it to the plant state first)."""
        X_WB = self._tools[side].EvalPoseInWorld(self._plant_context)
        out = (X_WB.rotation().matrix(), X_WB.translation())
        if with_velocity:
            V_WB = self._tools[side].EvalSpatialVelocityInWorld(self._plant_context)
            out += (V_WB.rotational(), V_WB.translational())
        return out

    def _initialize(self, context, discrete_state):
        grip, _ = self._closures(self._plant_state.Eval(context))
        prev = discrete_state.get_mutable_vector(self._prev_closed).get_mutable_value()
        prev[:] = [float(grip[s] >= GRIP_CLOSED) for s in SIDES]

    def _update(self, context, discrete_state):
        x = self._plant_state.Eval(context)
        grip, cut = self._closures(x)
        status = discrete_state.get_mutable_value(self._status)
        grasp = discrete_state.get_mutable_value(self._grasp)
        prev = discrete_state.get_mutable_value(self._prev_closed)
        closing = {}
        for i, side in enumerate(SIDES):
            closed = grip[side] >= GRIP_CLOSED
            closing[side] = closed and prev[i] < 0.5
            prev[i] = float(closed)
        # Only a closing gripper or a closed cutter acts near a peduncle: only their TCPs matter.
        tcps = {}
        active = [side for side in SIDES if closing[side] or cut[side] >= CUT_CLOSED]
        if active:
            self._plant.SetPositionsAndVelocities(self._plant_context, x)
        for side in active:
            R_WB, p_WB = self._tool(side)
            tcps[side] = (R_WB @ self._R_BT[side], p_WB + R_WB @ self._p_BT[side])
        for k in range(len(self._bunch_bodies)):
            s = status[2 * k : 2 * k + 2]  # views: writing them writes the state
            if active:
                R_WP, p_WP = self._bunch_pose(x, k)
                p_WG = p_WP + R_WP @ P_PG
            for i, side in enumerate(SIDES):
                if side in tcps:
                    R_WT, p_WT = tcps[side]
                    near = np.linalg.norm(p_WT - p_WG) <= self._radius
                    if near and cut[side] >= CUT_CLOSED:
                        s[0] = 0.0
                    if near and closing[side] and s[1] == 0:
                        s[1] = i + 1
                        grasp[4 * k : 4 * k + 4] = (
                            RotationMatrix(R_WT.T @ R_WP).ToQuaternion().wxyz()
                        )
                if s[1] == i + 1 and grip[side] < GRIP_OPEN:
                    s[1] = 0

    def _calc_forces(self, context, output):
        x = self._plant_state.Eval(context)
        status = context.get_discrete_state(self._status).value()
        # The applied forces are made once (body and point set); a step sets their wrenches.
        forces = []
        for k in range(len(self._bunch_bodies)):
            on_vine, held = status[2 * k] > 0.5, int(status[2 * k + 1])
            if on_vine:  # upright, where it grew
                applied = self._vine_applied[k]
                applied.F_Bq_W = SpatialForce(
                    _vine_wrench(
                        x,
                        self._iq[k],
                        self._iv[k],
                        self._p_PC[k],
                        self._anchors[k],
                        self._gains[k],
                        self._step,
                    )
                )
                forces.append(applied)
            if held:
                side = SIDES[held - 1]
                self._plant.SetPositionsAndVelocities(self._plant_context, x)
                R_WB, p_WB, w_WB, v_WB = self._tool(side, with_velocity=True)
                F, p_BC = _grasp_wrench(
                    x,
                    self._iq[k],
                    self._iv[k],
                    self._p_PC[k],
                    context.get_discrete_state(self._grasp).value()[4 * k : 4 * k + 4],
                    R_WB,
                    p_WB,
                    w_WB,
                    v_WB,
                    self._R_BT[side],
                    self._p_BT[side],
                    self._gains[k],
                    self._step,
                )
                on_bunch, on_tool = self._grasp_applied[k], self._tool_applied[side][k]
                on_bunch.F_Bq_W = SpatialForce(F)
                # Equal and opposite on the tool, at the same world point.
                on_tool.p_BoBq_B, on_tool.F_Bq_W = p_BC, SpatialForce(-F)
                forces += (on_bunch, on_tool)
        for side in SIDES:
            push = self._pushes[side].Eval(context)
            if np.count_nonzero(push):
                applied = self._push_applied[side]
                applied.F_Bq_W = SpatialForce(push[3:], push[:3])
                forces.append(applied)
        output.set_value(forces)


@numba.njit(cache=True)
def _bunch_kinematics(x, iq, iv, p_PC):
    """(R_WP, p_WC, ω_WP, v_WC): the bunch's orientation and its centre of mass C's position
    and velocity, from the plant state x (free body: q = [w x y z, p_W], v = [ω_W, v_W])."""
    R_WP = quaternion_to_rotation_nb(x[iq : iq + 4])
    w_WP = x[iv : iv + 3]
    p_PC_W = mv3_nb(R_WP, p_PC)
    return R_WP, x[iq + 4 : iq + 7] + p_PC_W, w_WP, x[iv + 3 : iv + 6] + cross3_nb(w_WP, p_PC_W)


@numba.njit(cache=True)
def _spring_damper(e, e_dot, k, c, step, gravity: bool) -> np.ndarray:
    """−k e − (k h + c) ė⁺: the spring–damper force (or torque) at the end of the step, with
    ė⁺ the end-of-step rate of the module docstring; ``step`` = [h, ω², 1 / (1 + 2 ζ ω h +
    ω² h²), g_W], and the gravity acceleration counts only if ``gravity``."""
    h, omega2, inv_d = step[0], step[1], step[2]
    out = np.empty(3)
    for i in range(3):
        a = step[3 + i] if gravity else 0.0
        rate = (e_dot[i] + h * (a - omega2 * e[i])) * inv_d
        out[i] = -k * e[i] - (k * h + c) * rate
    return out


@numba.njit(cache=True)
def _vine_wrench(x, iq, iv, p_PC, p_WP_anchor, gains, step):
    """[τ; f] in W at C of the vine spring–damper holding the bunch upright at its anchor."""
    kp, kd, kr, cr = gains
    R_WP, p_WC, w_WP, v_WC = _bunch_kinematics(x, iq, iv, p_PC)
    F = np.empty(6)
    F[:3] = _spring_damper(rotation_vector_nb(R_WP), w_WP, kr, cr, step, False)
    F[3:] = _spring_damper(p_WC - (p_WP_anchor + p_PC), v_WC, kp, kd, step, True)
    return F


@numba.njit(cache=True)
def _grasp_wrench(x, iq, iv, p_PC, quat_TP, R_WB, p_WB, w_WB, v_WB, R_BT, p_BT, gains, step):
    """[τ; f] in W at C on the bunch of the grasp spring–damper, and C in the tool body B
    (where the opposite wrench acts on the tool). The desired pose of P puts G on the TCP T
    with R_TP as at the grasp (``quat_TP``); the tool's own motion over the step is taken as
    uniform (the bunch is light against the arm)."""
    kp, kd, kr, cr = gains
    R_WP, p_WC, w_WP, v_WC = _bunch_kinematics(x, iq, iv, p_PC)
    R_WT = mm3_nb(R_WB, R_BT)
    p_WT = p_WB + mv3_nb(R_WB, p_BT)
    R_WP_des = mm3_nb(R_WT, quaternion_to_rotation_nb(quat_TP))
    p_WC_des = p_WT + mv3_nb(R_WP_des, p_PC - P_PG)
    v_W_des = v_WB + cross3_nb(w_WB, p_WC_des - p_WB)
    F = np.empty(6)
    rotation = rotation_vector_nb(mm3_nb(R_WP, R_WP_des.T))
    F[:3] = _spring_damper(rotation, w_WP - w_WB, kr, cr, step, False)
    F[3:] = _spring_damper(p_WC - p_WC_des, v_WC - v_W_des, kp, kd, step, True)
    return F, mv3_nb(R_WB.T, p_WC - p_WB)


def _matrix(wxyz) -> np.ndarray:
    return quaternion_to_rotation_nb(np.asarray(wxyz, float))


def _applied(body_index, p_BoBq_B) -> ExternallyAppliedSpatialForce:
    """A force on ``body_index`` at ``p_BoBq_B`` (in B); its wrench is set before use."""
    applied = ExternallyAppliedSpatialForce()
    applied.body_index = body_index
    applied.p_BoBq_B = np.asarray(p_BoBq_B, float)
    return applied
