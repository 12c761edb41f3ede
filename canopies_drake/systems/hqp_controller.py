"""The low-level layer as a Drake system: the strict-priority HQP controller (Section 5.1).

:class:`HQPControllerSystem` wraps :class:`canopies_drake.hqp.controller.HQPController` in a
periodic update (the control period, 10 ms by default): it reads the measured joints and head,
the desired end-effector trajectory, the compensated wrenches and the operational mode, and
holds the 18 joint velocity commands until the next tick, as the robot's velocity interface
expects. Everything a tick depends on from the previous one (the last command, for the
admittance's v(t − T) and the rate limit; the fault monitor's memory) is in the context's state.

Modes (``mode`` input, one entry per arm): 0 autonomous — admittance tracking the reference
with the controller config's ``autonomous`` gains; 1 guided — hand-guiding with the ``guided``
gains (K_p = 0, Section 5.2) under the tool speed cap. Switching is continuous: the
admittance's mass term keeps the end-effector velocity from one tick to the next, and the FSM
restarts the reference from the measured pose when it returns to autonomous mode. Any other
mode value is a fault.

Faults (:mod:`canopies_drake.hqp.faults`: a non-finite input on any port, a bad mode, a stale
state, frozen measurements, a joint overpowered or blocked, a solver failure) end in a
protective stop: zero command, status 4, and events on ``events``; ``cbf_values`` are still
computed from the measured state (they keep their last value only while the measured state is
not finite).

.. code-block:: yaml

    name: hqp_controller
    input_ports:
    - joint_position_measured      # 19
    - head_position_measured       # 2: pan, tilt [rad] (the head's safety points move with it)
    - pose_desired_left            # 7: p_W (m), quaternion wxyz
    - pose_desired_right
    - V_WE_desired_left            # 6: [v; ω] in W
    - V_WE_desired_right
    - A_WE_desired_left            # 6: [a; α] in W
    - A_WE_desired_right
    - wrench_W_external_left       # 6: [f; τ] applied to the tool, in W at the TCP
    - wrench_W_external_right
    - mode                         # 2: per arm, 0 autonomous, 1 guided
    - posture_reference            # optional, 32: q_d (16) then q̇_d (16), torso and arms
    - state_stale                  # optional, 1: > 0.5 while the station's state is stale
    output_ports:
    - joint_velocity_command       # 18
    - cbf_values                   # every CBF h (m or rad), in cbf_names order
    - cbf_thresholds               # the distance each h is measured above
    - level_violations             # ‖w_i*‖ per priority level
    - solver_status                # [status code, cascade time s, tick time s]
    - events                       # tuple[FaultEvent, ...]: faults, stops, resumptions

Status codes (:class:`canopies_drake.hqp.controller.TickStatus`): 0 optimal, 1 relaxed,
2 clamped bounds, 3 solver failure, 4 protective stop (zero command).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.controller_config import ControllerConfig
from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.faults import MonitorState
from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP
from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
from canopies_drake.joint_order import HEAD_JOINTS, NUM_COMMANDED, SIDES
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import RobotConfig

AUTONOMOUS, GUIDED = 0, 1


class HQPControllerSystem(LeafSystem):
    """The HQP controller; see the module docstring for ports and conventions.

    ``hierarchy`` names a file of ``configs/hierarchies``; ``home`` is the 19-vector whose
    torso and arm entries are the posture task's default target and whose base yaw is the
    parked heading it turns the base back to; ``velocity_scale`` shrinks the joint velocity
    limits (Section 6.1.1 runs at ±0.5 rad/s): one factor, or one per command (0 holds it).
    """

    def __init__(
        self,
        robot: RobotConfig,
        controller: ControllerConfig,
        home: np.ndarray,
        hierarchy: str = "figure11_admittance_posture",
        velocity_scale: float | np.ndarray = 1.0,
    ):
        super().__init__()
        self._config = controller
        kinematics = RobotKinematics(robot)
        self._hierarchy = build_hierarchy(
            load_hierarchy_config(hierarchy),
            robot,
            controller,
            kinematics.point_names,
            np.asarray(home)[3:],
            velocity_scale,
            base_yaw=float(home[2]),
        )
        self._core = HQPController(
            kinematics,
            self._hierarchy,
            HierarchicalQP(NUM_COMMANDED),
            controller.faults,
            controller.period,
            controller.tracking_lag,
        )
        # Warm-up: compile the kernels and size every output now, not in the first tick.
        state = kinematics.compute(np.asarray(home, float), np.zeros(len(HEAD_JOINTS)))
        refs = {
            s: EndEffectorReference(state.frames[f"{s}_tcp"].p_W, np.array([1.0, 0, 0, 0]))
            for s in SIDES
        }
        self._core.tick(np.asarray(home, float), TaskInputs(references=refs))
        self._core.reset()
        self.cbf_names = [
            f"{task.name}[{i}]"
            for task in self._hierarchy.barrier_tasks
            for i in range(len(self._hierarchy.last_rows[task.name].h))
        ]
        self._cbf_thresholds = np.concatenate(
            [self._hierarchy.last_rows[t.name].h_min for t in self._hierarchy.barrier_tasks]
        )
        self.level_names = list(self._hierarchy.names)

        self._q = self.DeclareVectorInputPort("joint_position_measured", 19)
        self._head = self.DeclareVectorInputPort("head_position_measured", len(HEAD_JOINTS))
        self._pose = {s: self.DeclareVectorInputPort(f"pose_desired_{s}", 7) for s in SIDES}
        self._V = {s: self.DeclareVectorInputPort(f"V_WE_desired_{s}", 6) for s in SIDES}
        self._A = {s: self.DeclareVectorInputPort(f"A_WE_desired_{s}", 6) for s in SIDES}
        self._wrench = {s: self.DeclareVectorInputPort(f"wrench_W_external_{s}", 6) for s in SIDES}
        self._mode = self.DeclareVectorInputPort("mode", len(SIDES))
        self._posture = self.DeclareVectorInputPort("posture_reference", 32)
        self._stale = self.DeclareVectorInputPort("state_stale", 1)

        n_cbf, n_levels = len(self.cbf_names), len(self.level_names)
        self._command = self.DeclareDiscreteState(NUM_COMMANDED)
        self._cbf = self.DeclareDiscreteState(BasicVector(np.full(n_cbf, np.inf)))
        self._violations = self.DeclareDiscreteState(n_levels)
        self._status = self.DeclareDiscreteState(3)
        self._monitor = self.DeclareAbstractState(AbstractValue.Make(MonitorState()))
        # The head's previous measured pan/tilt (rad) and whether it is set (its rate).
        self._head_previous = self.DeclareDiscreteState(3)
        self._events = self.DeclareAbstractState(AbstractValue.Make(()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(controller.period, 0.0, self._tick)
        self.DeclareStateOutputPort("joint_velocity_command", self._command)
        self.DeclareStateOutputPort("cbf_values", self._cbf)
        self.DeclareVectorOutputPort(
            "cbf_thresholds",
            n_cbf,
            lambda context, out: out.SetFromVector(self._cbf_thresholds),
            {self.nothing_ticket()},
        )
        self.DeclareStateOutputPort("level_violations", self._violations)
        self.DeclareStateOutputPort("solver_status", self._status)
        self.DeclareStateOutputPort("events", self._events)

    @property
    def hierarchy(self):
        """The tasks by level this controller solves (``hqp.hierarchy.Hierarchy``)."""
        return self._hierarchy

    def _inputs(self, context) -> TaskInputs:
        refs, wrenches = {}, {}
        for s in SIDES:
            pose = self._pose[s].Eval(context)
            refs[s] = EndEffectorReference(
                pose[:3], pose[3:], self._V[s].Eval(context), self._A[s].Eval(context)
            )
            wrenches[s] = self._wrench[s].Eval(context)
        inputs = TaskInputs(references=refs, wrench_W=wrenches)
        if self._posture.HasValue(context):
            posture = self._posture.Eval(context)
            inputs.posture, inputs.posture_rate = posture[:16], posture[16:]
        return inputs

    def _tick(self, context, state):
        if context.get_time() < 0.5 * self._config.period:
            # The tick at t = 0 only primes: its inputs may predate the first measurement (on
            # hardware, the first state message arrives after initialization). Stay still.
            return
        core = self._core
        core.previous_qdot = context.get_discrete_state(self._command).value()
        core.monitor_state = context.get_abstract_state(self._monitor).get_value()
        head = context.get_discrete_state(self._head_previous).value()
        core.previous_head = head[:2].copy() if head[2] > 0.5 else None
        stale = self._stale.HasValue(context) and not self._stale.Eval(context)[0] <= 0.5
        result = core.tick(
            self._q.Eval(context),
            self._inputs(context),
            self._head.Eval(context),
            mode=self._mode.Eval(context),
            stale=stale,
            t=context.get_time(),
        )
        discrete = state.get_mutable_discrete_state()
        discrete.get_mutable_vector(self._command).SetFromVector(result.qdot)
        if result.h is not None:
            discrete.get_mutable_vector(self._cbf).SetFromVector(result.h)
        violations = np.zeros(len(self.level_names))
        if not result.stopped:
            violations[: len(result.solution.violations)] = result.solution.violations
        discrete.get_mutable_vector(self._violations).SetFromVector(violations)
        discrete.get_mutable_vector(self._status).SetFromVector(
            [int(result.status), result.times_s["cascade"], result.times_s["total"]]
        )
        state.get_mutable_abstract_state(self._monitor).set_value(core.monitor_state)
        head = core.previous_head
        discrete.get_mutable_vector(self._head_previous).SetFromVector(
            [0.0, 0.0, 0.0] if head is None else [head[0], head[1], 1.0]
        )
        if result.events:
            events = context.get_abstract_state(self._events).get_value()
            state.get_mutable_abstract_state(self._events).set_value(events + tuple(result.events))
