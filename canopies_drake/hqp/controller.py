"""One control tick of the low-level layer: checks, kinematics, task rows, strict-priority cascade.

:class:`HQPController` is the numeric core the Drake controller system wraps; it can be driven
directly (benchmarks, kinematic rollouts, notebooks). Each :meth:`HQPController.tick` takes the
measured joint positions, the head angles, the task inputs and the per-arm mode, and returns
the 18 commanded velocities. The admittance's v(t − T) is the previous tick's command mapped
through the current Jacobian, J(q_k) q̇_{k−1}: the end effector's own commanded velocity, free
of sensor noise.

Every tick first runs the checks of :mod:`canopies_drake.hqp.faults` (non-finite inputs, a bad
mode, a stale or frozen state, a joint overpowered or blocked) and, after the cascade, records
a solver failure. While the protective stop holds, the command is zero and no cascade runs, but
the CBF values are still computed from the measured state (unless it is not finite): a stopped
robot still reports how safe it is. The command is never NaN; the result says why it stopped
(:attr:`TickResult.status`, :attr:`TickResult.events`), and the next motion starts from rest
through the rate limit.

The kinematics and task kernels are compiled by numba on first use (a few seconds, cached on
disk afterwards): call :meth:`HQPController.tick` once before the real loop starts.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field

import numpy as np

from canopies_drake.controller_config import FaultMonitorConfig
from canopies_drake.hqp.faults import FaultEvent, FaultMonitor, MonitorState, input_faults
from canopies_drake.hqp.hierarchy import Hierarchy
from canopies_drake.hqp.solver import HierarchicalQP, HQPSolution, HQPStatus, LevelStatus
from canopies_drake.hqp.tasks import Admittance, TaskInputs
from canopies_drake.joint_order import NUM_COMMANDED, SIDES
from canopies_drake.kinematics import KinematicState, RobotKinematics, integrate_command


class TickStatus(enum.IntEnum):
    """Outcome of a tick, as the controller system's ``solver_status[0]`` publishes it."""

    OPTIMAL = 0
    RELAXED = 1
    CLAMPED_BOUNDS = 2
    SOLVER_FAILURE = 3
    PROTECTIVE_STOP = 4


_FROM_SOLVER = {
    HQPStatus.OPTIMAL: TickStatus.OPTIMAL,
    HQPStatus.RELAXED: TickStatus.RELAXED,
    HQPStatus.CLAMPED_BOUNDS: TickStatus.CLAMPED_BOUNDS,
    HQPStatus.SOLVER_FAILURE: TickStatus.SOLVER_FAILURE,
}


@dataclass
class TickResult:
    qdot: np.ndarray  # 18 commanded velocities
    solution: HQPSolution
    state: KinematicState | None  # None when the measurement is not finite
    times_s: dict[str, float]  # kinematics, rows, cascade, total
    status: TickStatus = TickStatus.OPTIMAL
    #: Every CBF value h (m or rad) from the measured state, in the hierarchy's task order; None
    #: when the measurement is not finite.
    h: np.ndarray | None = None
    events: list[FaultEvent] = field(default_factory=list)

    @property
    def stopped(self) -> bool:
        return self.status is TickStatus.PROTECTIVE_STOP


class HQPController:
    """Checks + kinematics + hierarchy + cascade, with what one tick needs from the previous:
    ``previous_qdot``, ``previous_head`` (the head's measured pan/tilt, for its rate; None: no
    sample yet) and the fault monitor's ``monitor_state`` (a Drake system keeps them in its
    context and sets them before each tick)."""

    def __init__(
        self,
        kinematics: RobotKinematics,
        hierarchy: Hierarchy,
        solver: HierarchicalQP,
        faults: FaultMonitorConfig | None = None,
        period: float = 0.01,
        tracking_lag: float = 0.0,
    ):
        self.kinematics = kinematics
        self.hierarchy = hierarchy
        self.solver = solver
        self._speed_limits = [
            t for tasks in hierarchy.tasks for t in tasks if t.name == "tool_speed_limit"
        ]
        speed_cap = min((t.max_speed for t in self._speed_limits), default=math.inf)
        self.monitor = FaultMonitor(faults or FaultMonitorConfig(), period, speed_cap, tracking_lag)
        self.period = period
        self.previous_qdot = np.zeros(NUM_COMMANDED)
        self.previous_head: np.ndarray | None = None
        self.monitor_state = MonitorState()
        self._ticks = 0
        self._admittances = [
            task for tasks in hierarchy.tasks for task in tasks if isinstance(task, Admittance)
        ]
        self._admittance_frames = {
            side: task.frames[side] for task in self._admittances for side in task.sides
        }

    def _stop(self, reason: str) -> HQPSolution:
        names = self.hierarchy.names
        return HQPSolution(
            qdot=np.zeros(NUM_COMMANDED),
            slacks=[np.zeros(0) for _ in names],
            violations=[0.0] * len(names),
            status=HQPStatus.SOLVER_FAILURE,
            level_status=[LevelStatus.NOT_SOLVED] * len(names),
            level_names=list(names),
            level_times_s=[0.0] * len(names),
            clamped_rows=[np.zeros(0, int) for _ in names],
            message=reason,
        )

    def reset(self, qdot: np.ndarray | None = None) -> None:
        """Forgets the previous command (rest, or ``qdot``) and every fault."""
        self.previous_qdot = np.zeros(NUM_COMMANDED) if qdot is None else np.array(qdot)
        self.previous_head = None
        self.monitor_state = MonitorState()

    def _check_inputs(self, q, head, inputs: TaskInputs, mode, stale: bool) -> dict[str, str]:
        arrays = {"joint_position_measured": np.asarray(q, float)}
        if head is not None:
            arrays["head_position_measured"] = np.asarray(head, float)
        for side, ref in inputs.references.items():
            arrays[f"pose_desired_{side}"] = np.concatenate((ref.p, ref.quaternion_wxyz))
            arrays[f"V_WE_desired_{side}"] = np.asarray(ref.velocity, float)
            arrays[f"A_WE_desired_{side}"] = np.asarray(ref.acceleration, float)
        for side, wrench in inputs.wrench_W.items():
            arrays[f"wrench_W_external_{side}"] = np.asarray(wrench, float)
        if inputs.posture is not None:
            arrays["posture_reference"] = np.concatenate((inputs.posture, inputs.posture_rate))
        if mode is not None:
            arrays["mode"] = np.asarray(mode, float)
        return input_faults(arrays, stale)

    def _is_guided(self, side: str, mode) -> bool:
        """Whether ``side`` is hand-guided this tick (by ``mode``, else by the tasks' modes)."""
        if mode is not None:
            value = mode[SIDES.index(side)]
            return value == 1.0 or not math.isfinite(value)
        return any(not t.tracking.get(side, True) for t in self._admittances)

    def _guided_force(self, inputs: TaskInputs, mode) -> float:
        """The largest force [N] on a hand-guided tool (0 without a mode)."""
        if mode is None:
            return 0.0
        forces = [
            float(np.linalg.norm(np.asarray(inputs.wrench_W.get(side, np.zeros(6)))[:3]))
            for side, m in zip(SIDES, mode, strict=True)
            if m == 1.0
        ]
        return max(forces, default=0.0)

    def tick(
        self,
        q: np.ndarray,
        inputs: TaskInputs,
        head: np.ndarray | None = None,
        *,
        mode=None,
        stale: bool = False,
        t: float | None = None,
    ) -> TickResult:
        """One tick at measured positions ``q`` (19) and head pan/tilt ``head`` (rad); ``mode``
        (one entry per arm of :data:`~canopies_drake.joint_order.SIDES`: 0 autonomous, 1
        guided; None keeps the tasks' modes) switches the operational tasks; ``stale`` says
        the station's state is stale; ``t`` stamps the events (default: ticks × period)."""
        t0 = time.perf_counter()
        t = self._ticks * self.period if t is None else t
        self._ticks += 1
        faults = self._check_inputs(q, head, inputs, mode, stale)
        non_finite = faults.get("non_finite_input", "")
        state, fields = None, {}
        if "joint_position_measured" not in non_finite and "head_position" not in non_finite:
            state = self.kinematics.compute(q, head)
            tools = {
                side: state.frames[frame].p_W
                for side, frame in self._admittance_frames.items()
                if self._is_guided(side, mode)
            }
            motion, fields = self.monitor.motion_faults(
                self.monitor_state, q, self.previous_qdot, tools
            )
            faults.update(motion)
        if mode is not None and "mode" not in non_finite and "bad_mode" not in faults:
            for side, m in zip(SIDES, mode, strict=True):
                self.hierarchy.set_guided(side, m == 1.0)
        t1 = t2 = time.perf_counter()
        inputs.previous_qdot = self.previous_qdot
        inputs.head_rate = self._head_rate(head, non_finite)
        solution = h = None
        if not faults and not self.monitor_state.stopped:
            solution, h, t2 = self._solve(state, inputs, faults)
        force = 0.0 if non_finite else self._guided_force(inputs, mode)
        self.monitor_state, events, stopped = self.monitor.update(
            self.monitor_state, t, faults, force, **fields
        )
        if solution is None or stopped:
            if h is None and state is not None:
                h = self.hierarchy.barrier_values(state, inputs)
            if solution is None:
                reasons = "; ".join(f"{k}: {v}" for k, v in faults.items())
                solution = self._stop(f"protective stop ({reasons or 'resuming'})")
            qdot, status = np.zeros(NUM_COMMANDED), TickStatus.PROTECTIVE_STOP
        else:
            qdot, status = solution.qdot, _FROM_SOLVER[solution.status]
        t3 = time.perf_counter()
        self.previous_qdot = qdot
        times = {"kinematics": t1 - t0, "rows": t2 - t1, "cascade": t3 - t2, "total": t3 - t0}
        return TickResult(qdot, solution, state, times, status, h, events)

    def _head_rate(self, head, non_finite: str) -> np.ndarray | None:
        """The head's pan/tilt rate [rad/s] by backward difference over one period (None
        without two finite samples); keeps this tick's sample."""
        if head is None or "head_position" in non_finite:
            self.previous_head = None
            return None
        head = np.array(head, float)
        previous, self.previous_head = self.previous_head, head
        return None if previous is None else (head - previous) / self.period

    def _midpoint(self, state: KinematicState, head_rate) -> KinematicState | None:
        """The state half a tick ahead along the previous command and the head's rate, for the
        tool speed cap (:class:`~canopies_drake.hqp.limits.ToolSpeedLimit`); None while no
        guided tool has a cap (it costs one more kinematics evaluation)."""
        if not any(t.active for t in self._speed_limits):
            return None
        half = 0.5 * self.period
        q = integrate_command(state.q, self.previous_qdot, half)
        head = self.previous_head  # this tick's sample (None: the state was computed without)
        if head is not None and head_rate is not None:
            head = head + half * head_rate
        return self.kinematics.compute(q, head)

    def _solve(self, state: KinematicState, inputs: TaskInputs, faults: dict[str, str]):
        """The cascade on this tick's rows: (solution or None, CBF values, time after the rows).
        Rows that fail their checks and a failed cascade are entered in ``faults``."""
        inputs.ee_velocity_previous = {
            side: state.frames[frame].J_W @ self.previous_qdot
            for side, frame in self._admittance_frames.items()
        }
        inputs.midpoint = self._midpoint(state, inputs.head_rate)
        try:
            levels = self.hierarchy.levels(state, inputs)
        except ValueError as e:  # a row the input checks did not foresee
            faults["non_finite_input"] = f"rows rejected: {e}"
            return None, None, time.perf_counter()
        h = self.hierarchy.last_barrier_values()
        t2 = time.perf_counter()
        solution = self.solver.solve(levels)
        if not solution.ok:
            faults["solver_failure"] = solution.message
        return solution, h, t2
