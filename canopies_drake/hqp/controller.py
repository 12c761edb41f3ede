"""One control tick of the low-level layer: kinematics, task rows, strict-priority cascade.

:class:`HQPController` is the numeric core the Drake controller system wraps; it can be driven
directly (benchmarks, kinematic rollouts, notebooks). Each :meth:`HQPController.tick` takes the
measured joint positions and the task inputs and returns the 18 commanded velocities. The
admittance's v(t − T) is the previous tick's command mapped through the current Jacobian,
J(q_k) q̇_{k−1}: the end effector's own commanded velocity, free of sensor noise. A solver
failure yields zero velocity (the solver's contract), and so does a tick whose rows cannot be
built (non-finite measurements or inputs make the level checks fail): the result then says
``solver_failure`` with the reason, and the next tick starts from rest.

The kinematics and task kernels are compiled by numba on first use (a few seconds, cached on
disk afterwards): call :meth:`HQPController.tick` once before the real loop starts.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from canopies_drake.hqp.hierarchy import Hierarchy
from canopies_drake.hqp.solver import HierarchicalQP, HQPSolution, HQPStatus, LevelStatus
from canopies_drake.hqp.tasks import Admittance, TaskInputs
from canopies_drake.joint_order import NUM_COMMANDED
from canopies_drake.kinematics import KinematicState, RobotKinematics


@dataclass
class TickResult:
    qdot: np.ndarray  # 18 commanded velocities
    solution: HQPSolution
    state: KinematicState
    times_s: dict[str, float]  # kinematics, rows, cascade, total


class HQPController:
    """Kinematics + hierarchy + cascade, with the state one tick needs from the previous."""

    def __init__(self, kinematics: RobotKinematics, hierarchy: Hierarchy, solver: HierarchicalQP):
        self.kinematics = kinematics
        self.hierarchy = hierarchy
        self.solver = solver
        self.previous_qdot = np.zeros(NUM_COMMANDED)
        self._admittance_frames = {
            side: task.frames[side]
            for tasks in hierarchy.tasks
            for task in tasks
            if isinstance(task, Admittance)
            for side in task.sides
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
            message=f"rows rejected: {reason}",
        )

    def reset(self, qdot: np.ndarray | None = None) -> None:
        self.previous_qdot = np.zeros(NUM_COMMANDED) if qdot is None else np.array(qdot)

    def tick(self, q: np.ndarray, inputs: TaskInputs, head: np.ndarray | None = None) -> TickResult:
        t0 = time.perf_counter()
        state = self.kinematics.compute(q, head)
        t1 = time.perf_counter()
        inputs.ee_velocity_previous = {
            side: state.frames[frame].J_W @ self.previous_qdot
            for side, frame in self._admittance_frames.items()
        }
        try:
            levels = self.hierarchy.levels(state, inputs)
        except ValueError as e:  # NaN or inf in the measurements or the task inputs
            levels, rejected = None, str(e)
        t2 = time.perf_counter()
        solution = self.solver.solve(levels) if levels is not None else self._stop(rejected)
        t3 = time.perf_counter()
        qdot = solution.qdot  # finite by the solver's contract (zero on any failure)
        self.previous_qdot = qdot
        return TickResult(
            qdot,
            solution,
            state,
            {
                "kinematics": t1 - t0,
                "rows": t2 - t1,
                "cascade": t3 - t2,
                "total": t3 - t0,
            },
        )
