"""The low-level layer as a Drake system: the strict-priority HQP controller (Section 5.1).

:class:`HQPControllerSystem` wraps :class:`canopies_drake.hqp.controller.HQPController` in a
periodic discrete update (the control period, 10 ms by default): it reads the measured joints,
the desired end-effector trajectory, the compensated wrenches and the operational mode, and
holds the 18 joint velocity commands until the next tick, as the robot's velocity interface
expects. Everything a tick depends on from the previous one (the last command, for the
admittance's v(t − T)) is in the context's discrete state.

Modes (``mode`` input, one entry per arm): 0 autonomous — admittance tracking the reference
with the controller config's ``autonomous`` gains; 1 guided — hand-guiding with the ``guided``
gains (K_p = 0, Section 5.2). Switching is continuous: the admittance's mass term keeps the
end-effector velocity from one tick to the next, and the FSM restarts the reference from the
measured pose when it returns to autonomous mode.

.. code-block:: yaml

    name: hqp_controller
    input_ports:
    - joint_position_measured      # 19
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
    output_ports:
    - joint_velocity_command       # 18
    - cbf_values                   # every CBF h (m or rad), in cbf_names order
    - cbf_thresholds               # the distance each h is measured above
    - level_violations             # ‖w_i*‖ per priority level
    - solver_status                # [status code, cascade time s, tick time s]

Status codes: 0 optimal, 1 relaxed, 2 clamped bounds, 3 solver failure (zero command).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.hierarchy import (
    admittance_diagonals,
    build_hierarchy,
    load_hierarchy_config,
)
from canopies_drake.hqp.solver import HierarchicalQP, HQPStatus
from canopies_drake.hqp.tasks import Admittance, EndEffectorReference, TaskInputs
from canopies_drake.joint_order import NUM_COMMANDED, SIDES
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.scenarios import ControllerConfig, RobotConfig

STATUS_CODES = {
    HQPStatus.OPTIMAL: 0,
    HQPStatus.RELAXED: 1,
    HQPStatus.CLAMPED_BOUNDS: 2,
    HQPStatus.SOLVER_FAILURE: 3,
}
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
        self._core = HQPController(kinematics, self._hierarchy, HierarchicalQP(NUM_COMMANDED))
        self._admittance = next(
            (t for tasks in self._hierarchy.tasks for t in tasks if isinstance(t, Admittance)), None
        )
        self._gains = {
            AUTONOMOUS: admittance_diagonals(controller.autonomous),
            GUIDED: admittance_diagonals(controller.guided),
        }
        # Warm-up: compile the kernels and size every output now, not in the first tick.
        state = kinematics.compute(np.asarray(home, float))
        refs = {
            s: EndEffectorReference(state.frames[f"{s}_tcp"].p_W, np.array([1.0, 0, 0, 0]))
            for s in SIDES
        }
        self._core.tick(np.asarray(home, float), TaskInputs(references=refs))
        self._core.reset()
        self.cbf_names = [
            f"{name}[{i}]"
            for name, rows in self._hierarchy.last_rows.items()
            if rows.h is not None
            for i in range(len(rows.h))
        ]
        self._cbf_thresholds = np.concatenate(
            [r.h_min for r in self._hierarchy.last_rows.values() if r.h is not None]
        )
        self.level_names = list(self._hierarchy.names)

        self._q = self.DeclareVectorInputPort("joint_position_measured", 19)
        self._pose = {s: self.DeclareVectorInputPort(f"pose_desired_{s}", 7) for s in SIDES}
        self._V = {s: self.DeclareVectorInputPort(f"V_WE_desired_{s}", 6) for s in SIDES}
        self._A = {s: self.DeclareVectorInputPort(f"A_WE_desired_{s}", 6) for s in SIDES}
        self._wrench = {s: self.DeclareVectorInputPort(f"wrench_W_external_{s}", 6) for s in SIDES}
        self._mode = self.DeclareVectorInputPort("mode", len(SIDES))
        self._posture = self.DeclareVectorInputPort("posture_reference", 32)

        n_cbf, n_levels = len(self.cbf_names), len(self.level_names)
        self._command = self.DeclareDiscreteState(NUM_COMMANDED)
        self._cbf = self.DeclareDiscreteState(BasicVector(np.full(n_cbf, np.inf)))
        self._violations = self.DeclareDiscreteState(n_levels)
        self._status = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(controller.period, 0.0, self._tick)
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

    def _tick(self, context, discrete_state):
        if context.get_time() < 0.5 * self._config.period:
            # The tick at t = 0 only primes: its inputs may predate the first measurement (on
            # hardware, the first state message arrives after initialization). Stay still.
            return
        if self._admittance is not None:
            mode = self._mode.Eval(context).tolist()  # Python floats: round() is cheap
            for i, side in enumerate(SIDES):
                if side in self._admittance.sides:
                    guided = int(round(mode[i])) == GUIDED
                    self._admittance.set_mode(
                        side,
                        *self._gains[GUIDED if guided else AUTONOMOUS],
                        track_reference=not guided,
                    )
        self._core.previous_qdot = context.get_discrete_state(self._command).value()
        result = self._core.tick(self._q.Eval(context), self._inputs(context))
        discrete_state.get_mutable_vector(self._command).SetFromVector(result.qdot)
        h = [r.h for r in self._hierarchy.last_rows.values() if r.h is not None]
        if len(h) and result.solution.ok:
            discrete_state.get_mutable_vector(self._cbf).SetFromVector(np.concatenate(h))
        violations = np.zeros(len(self.level_names))
        violations[: len(result.solution.violations)] = result.solution.violations
        discrete_state.get_mutable_vector(self._violations).SetFromVector(violations)
        discrete_state.get_mutable_vector(self._status).SetFromVector(
            [
                STATUS_CODES[result.solution.status],
                result.times_s["cascade"],
                result.times_s["total"],
            ]
        )
