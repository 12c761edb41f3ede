"""The robot's internal low-level servos, as a velocity-controlled robot exposes them.

The 18 commanded velocities (see :mod:`canopies_drake.joint_order`) are saturated at the
hardware limits and integrated into a position reference q_ref, which the plant's built-in joint
PD (SAP, implicit) tracks together with the velocity: τ = kp (q_ref − q) + kd (v_cmd − v). q_ref is
kept within e_max = min(``max_tracking_error``, effort limit / kp) of where q will be at the end
of the plant's step (q + h·v: the PD is implicit): a blocked joint pushes with a bounded torque
instead of winding up, and a drive at its effort limit (the wrist's 10 N·m over its 1 kg·m²
reflected inertia follows at most ~9 rad/s²) builds no lag that it would later make up by
overshooting its velocity limit (anti-windup). q_ref is not clipped at the position limits: the
plant's joint limits are the physical stops, and a reference stuck at a limit would leave a
loaded joint sagging short of it, where the controller's limit CBF still sees room to move.
The unicycle base maps (v, ω) to planar rates with the measured yaw θ:
ẋ = v cos θ, ẏ = v sin θ, yaw rate = ω;
the stiff x/y servos then forbid lateral slip, as the tracks do. Head joints follow position
commands; each tool's command is [gripper closure, cutter closure] in [0, 1] (0 open).

This runs at every plant step, so the arithmetic is in numba kernels that write straight into
the output and state vectors.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.joint_order import (
    HEAD_JOINTS,
    MEASURED_JOINTS,
    NUM_COMMANDED,
    SIDES,
    TOOL_JOINTS,
)
from canopies_drake.robot_model import robot_index_map
from canopies_drake.station.robot_sdf import CUTTER_STROKE, FINGER_STROKE


class VelocityServo(LeafSystem):
    """Turns the robot's commands into the desired state of the plant's joint PD controllers.

    .. code-block:: yaml

        name: velocity_servo
        input_ports:
        - joint_velocity_command
        - head_position_command
        - tool_command_left
        - tool_command_right
        - robot_state
        output_ports:
        - desired_state

    ``desired_state`` is [q_d; v_d] over the robot's actuators in actuator order, as the plant's
    ``desired_state`` input for the robot instance expects: q_d = q_ref and v_d = the saturated,
    unicycle-mapped command on the measured joints, the clipped head command and the tool
    strokes of the tool commands (v_d = 0 there), and the measured q on any other actuated
    joint. Every ``period`` the update integrates q_ref with those rates, then clamps it to
    ``max_tracking_error`` of q.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        robot_instance,
        velocity_lower,
        velocity_upper,
        *,
        period: float,
        max_tracking_error: float,
    ):
        super().__init__()
        self._period = period
        self._v_lo = np.asarray(velocity_lower, float)
        self._v_hi = np.asarray(velocity_upper, float)
        self._iq, iv = robot_index_map(plant, robot_instance, MEASURED_JOINTS)
        self._iv = iv + plant.num_positions(robot_instance)  # in the robot state [q; v]
        self._head_limits = np.array(
            [
                [
                    plant.GetJointByName(n, robot_instance).position_lower_limits()[0],
                    plant.GetJointByName(n, robot_instance).position_upper_limits()[0],
                ]
                for n in HEAD_JOINTS
            ]
        )
        # Actuator order: where each actuated joint sits in q, and which command drives it.
        actuators = [
            plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(robot_instance)
        ]
        names = [a.joint().name() for a in actuators]
        act_q = robot_index_map(plant, robot_instance, names)[0]
        self._act_from_measured = np.array([names.index(n) for n in MEASURED_JOINTS])
        # Anti-windup: no more position error than the drive's effort limit can act on.
        self._max_error = np.array(
            [
                min(max_tracking_error, a.effort_limit() / a.get_controller_gains().p)
                for a in (actuators[i] for i in self._act_from_measured)
            ]
        )
        self._act_head = np.array([names.index(n) for n in HEAD_JOINTS])
        # Per side: the actuators of finger a, finger b and the cutter.
        self._act_tool = np.array([[names.index(n) for n in TOOL_JOINTS[s]] for s in SIDES])
        driven = set(self._act_from_measured) | set(self._act_head) | set(self._act_tool.ravel())
        self._act_rest = np.array([i for i in range(len(names)) if i not in driven], dtype=int)
        self._q_rest = act_q[self._act_rest]
        self._command = self.DeclareVectorInputPort("joint_velocity_command", NUM_COMMANDED)
        self._head = self.DeclareVectorInputPort("head_position_command", len(HEAD_JOINTS))
        self._tools = [self.DeclareVectorInputPort(f"tool_command_{s}", 2) for s in SIDES]
        self._state = self.DeclareVectorInputPort(
            "robot_state", plant.num_multibody_states(robot_instance)
        )
        self._q_ref = self.DeclareDiscreteState(BasicVector(np.zeros(len(MEASURED_JOINTS))))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._integrate)
        self.DeclareVectorOutputPort("desired_state", 2 * len(actuators), self._calc_desired)

    def _initialize(self, context, discrete_state):
        q = self._state.Eval(context)[self._iq]
        discrete_state.get_mutable_vector(self._q_ref).SetFromVector(q)

    def _integrate(self, context, discrete_state):
        _integrate_reference(
            context.get_discrete_state(self._q_ref).value(),
            self._command.Eval(context),
            self._state.Eval(context),
            self._iq,
            self._iv,
            self._v_lo,
            self._v_hi,
            self._period,
            self._max_error,
            discrete_state.get_mutable_vector(self._q_ref).get_mutable_value(),
        )

    def _calc_desired(self, context, output):
        _desired_state(
            self._state.Eval(context),
            context.get_discrete_state(self._q_ref).value(),
            self._command.Eval(context),
            self._head.Eval(context),
            self._tools[0].Eval(context),
            self._tools[1].Eval(context),
            self._iq,
            self._v_lo,
            self._v_hi,
            self._head_limits,
            self._act_from_measured,
            self._act_head,
            self._act_tool,
            self._act_rest,
            self._q_rest,
            output.get_mutable_value(),
        )


@numba.njit(cache=True)
def _desired_state(
    x,
    q_ref,
    u,
    head,
    tool_left,
    tool_right,
    iq,
    v_lo,
    v_hi,
    head_limits,
    act_measured,
    act_head,
    act_tool,
    act_rest,
    q_rest,
    out,
):
    """Fills ``out`` = [q_d; v_d] (see :class:`VelocityServo`); ``x`` is the robot state."""
    n = len(out) // 2
    out[n:] = 0.0
    rates = _joint_rates(u, x[iq[2]], v_lo, v_hi)
    for i in range(len(act_measured)):
        out[act_measured[i]] = q_ref[i]
        out[n + act_measured[i]] = rates[i]
    for i in range(len(act_head)):
        out[act_head[i]] = min(max(head[i], head_limits[i, 0]), head_limits[i, 1])
    for side in range(2):
        command = tool_left if side == 0 else tool_right
        grip = min(max(command[0], 0.0), 1.0)
        cut = min(max(command[1], 0.0), 1.0)
        finger = FINGER_STROKE * (1.0 - grip)
        out[act_tool[side, 0]] = finger
        out[act_tool[side, 1]] = finger
        out[act_tool[side, 2]] = CUTTER_STROKE * cut
    for i in range(len(act_rest)):
        out[act_rest[i]] = x[q_rest[i]]


@numba.njit(cache=True)
def _joint_rates(u, yaw, v_lo, v_hi) -> np.ndarray:
    """The command ``u`` (18) saturated at [v_lo, v_hi] and mapped to the 19 measured-joint
    rates: the base (v, ω) becomes (ẋ, ẏ, yaw rate) at the measured ``yaw``."""
    v = min(max(u[0], v_lo[0]), v_hi[0])
    omega = min(max(u[1], v_lo[1]), v_hi[1])
    rates = np.empty(len(u) + 1)
    rates[0], rates[1], rates[2] = v * math.cos(yaw), v * math.sin(yaw), omega
    for k in range(2, len(u)):
        rates[k + 1] = min(max(u[k], v_lo[k]), v_hi[k])
    return rates


@numba.njit(cache=True)
def _integrate_reference(q_ref, u, x, iq, iv, v_lo, v_hi, period, max_error, out):
    """out = q_ref + period · (the joint rates of command ``u``), each clamped to its
    ``max_error`` of q one period ahead at the measured velocity (``x`` is the robot state
    [q; v]): the plant's PD is implicit and acts on the position at the end of its step."""
    rates = _joint_rates(u, x[iq[2]], v_lo, v_hi)
    for i in range(len(q_ref)):
        q = x[iq[i]] + period * x[iv[i]]
        out[i] = min(max(q_ref[i] + period * rates[i], q - max_error[i]), q + max_error[i])
