"""The robot's internal low-level servos, as a velocity-controlled robot exposes them.

The 18 commanded velocities (see :mod:`canopies_drake.joint_order`) are saturated at the
hardware limits and integrated into a position reference q_ref, which the plant's built-in joint
PD (SAP, implicit) tracks together with the velocity: τ = kp (q_ref − q) + kd (v_cmd − v). q_ref is
kept within ``max_tracking_error`` of the measured q, so a blocked joint pushes with a bounded
torque instead of winding up. q_ref is not clipped at the position limits: the plant's joint
limits are the physical stops, and a reference stuck at a limit would leave a loaded joint
sagging short of it, where the controller's limit CBF still sees room to move. The unicycle
base maps (v, ω) to planar rates with the measured yaw θ:
ẋ = v cos θ, ẏ = v sin θ, yaw rate = ω;
the stiff x/y servos then forbid lateral slip, as the tracks do. Head joints follow position
commands; each tool's command is [gripper closure, cutter closure] in [0, 1] (0 open).
"""

from __future__ import annotations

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
from canopies_drake.station.robot_sdf import CUTTER_STROKE, FINGER_STROKE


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
    ``desired_state`` input for the robot instance expects.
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
        self._max_error = max_tracking_error
        self._v_lo = np.asarray(velocity_lower, float)
        self._v_hi = np.asarray(velocity_upper, float)
        self._nq = plant.num_positions(robot_instance)
        self._iq, self._iv = robot_index_map(plant, robot_instance, MEASURED_JOINTS)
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
        self._act_q = robot_index_map(plant, robot_instance, names)[0]
        self._act_from_measured = np.array([names.index(n) for n in MEASURED_JOINTS])
        self._act_head = np.array([names.index(n) for n in HEAD_JOINTS])
        self._act_tool = {s: np.array([names.index(n) for n in TOOL_JOINTS[s]]) for s in SIDES}
        self._command = self.DeclareVectorInputPort("joint_velocity_command", NUM_COMMANDED)
        self._head = self.DeclareVectorInputPort("head_position_command", len(HEAD_JOINTS))
        self._tools = {s: self.DeclareVectorInputPort(f"tool_command_{s}", 2) for s in SIDES}
        self._state = self.DeclareVectorInputPort(
            "robot_state", plant.num_multibody_states(robot_instance)
        )
        self._q_ref = self.DeclareDiscreteState(BasicVector(np.zeros(len(MEASURED_JOINTS))))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._integrate)
        self.DeclareVectorOutputPort("desired_state", 2 * len(actuators), self._calc_desired)

    def joint_rates(self, context) -> np.ndarray:
        """The saturated command mapped to the 19 measured-joint rates (base via unicycle)."""
        u = np.clip(self._command.Eval(context), self._v_lo, self._v_hi)
        yaw = self._state.Eval(context)[self._iq[2]]
        v, omega = u[0], u[1]
        return np.concatenate(([v * np.cos(yaw), v * np.sin(yaw), omega], u[2:]))

    def _initialize(self, context, discrete_state):
        q = self._state.Eval(context)[self._iq]
        discrete_state.get_mutable_vector(self._q_ref).SetFromVector(q)

    def _integrate(self, context, discrete_state):
        q = self._state.Eval(context)[self._iq]
        q_ref = context.get_discrete_state(self._q_ref).value() + self._period * self.joint_rates(
            context
        )
        q_ref = np.clip(q_ref, q - self._max_error, q + self._max_error)
        discrete_state.get_mutable_vector(self._q_ref).SetFromVector(q_ref)

    def _calc_desired(self, context, output):
        n = len(self._act_q)
        q_d = self._state.Eval(context)[: self._nq][self._act_q].copy()
        v_d = np.zeros(n)
        q_d[self._act_from_measured] = context.get_discrete_state(self._q_ref).value()
        v_d[self._act_from_measured] = self.joint_rates(context)
        q_d[self._act_head] = np.clip(self._head.Eval(context), *self._head_limits.T)
        for side in SIDES:
            grip, cut = np.clip(self._tools[side].Eval(context), 0.0, 1.0)
            finger = FINGER_STROKE * (1.0 - grip)
            q_d[self._act_tool[side]] = (finger, finger, CUTTER_STROKE * cut)
        output.SetFromVector(np.concatenate((q_d, v_d)))
