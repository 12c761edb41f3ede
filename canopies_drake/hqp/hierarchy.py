"""Task hierarchies: which tasks sit at which priority level, loaded from ``configs/hierarchies``.

A hierarchy file lists levels from the highest priority down, each with its tasks::

    levels:
      - name: joint_limits
        tasks: [{task: joint_limits}]
      - name: safety
        tasks: [{task: self_collisions}, {task: virtual_walls}]
      - name: operational
        tasks: [{task: admittance, sides: [left, right]}]

Task names: ``joint_limits``, ``virtual_walls``, ``self_collisions``, ``tool_speed_limit``,
``admittance``, ``hand_guiding``, ``posture``. Parameters come from the robot config (limits,
safety geometry) and the controller config (Table 2); ``sides`` picks the arms of an
operational task and ``gain`` overrides the posture gains (16 values).
"""

from dataclasses import dataclass, field

import numpy as np

from canopies_drake.config import CONFIGS_DIR, load_typed
from canopies_drake.controller_config import AdmittanceGains, ControllerConfig
from canopies_drake.hqp.solver import Level
from canopies_drake.hqp.tasks import (
    Admittance,
    HandGuiding,
    JointLimits,
    Posture,
    Rows,
    SelfCollisions,
    Task,
    TaskInputs,
    ToolSpeedLimit,
    VirtualWalls,
)
from canopies_drake.joint_order import SIDES, TORSO_JOINTS
from canopies_drake.kinematics import KinematicState
from canopies_drake.robot_config import RobotConfig

TASK_NAMES = (
    "joint_limits",
    "virtual_walls",
    "self_collisions",
    "tool_speed_limit",
    "admittance",
    "hand_guiding",
    "posture",
)


@dataclass
class TaskSpec:
    task: str = ""
    sides: list[str] = field(default_factory=lambda: list(SIDES))
    gain: list[float] = field(default_factory=list)

    def validate(self) -> None:
        if self.task not in TASK_NAMES:
            raise ValueError(f"task: unknown task {self.task!r} (known: {', '.join(TASK_NAMES)})")
        for side in self.sides:
            if side not in SIDES:
                raise ValueError(f"{self.task}.sides: unknown side {side!r}, expected left/right")
        if self.gain and len(self.gain) != 16:
            raise ValueError(
                f"{self.task}.gain: expected 16 gains (torso yaw, lift, 14 arm joints), "
                f"got {len(self.gain)}"
            )
        if self.gain and self.task != "posture":
            raise ValueError(f"{self.task}.gain: only the posture task takes a gain")


@dataclass
class LevelSpec:
    name: str = ""
    tasks: list[TaskSpec] = field(default_factory=list)

    def validate(self) -> None:
        if not self.tasks:
            raise ValueError(f"{self.name}.tasks: a level needs at least one task")


@dataclass
class HierarchyConfig:
    levels: list[LevelSpec] = field(default_factory=list)

    def validate(self) -> None:
        if not self.levels:
            raise ValueError("levels: expected at least one level")


def load_hierarchy_config(name: str) -> HierarchyConfig:
    """Loads ``configs/hierarchies/NAME.yaml`` (or a path ending in .yaml)."""
    path = CONFIGS_DIR / "hierarchies" / f"{name}.yaml" if not name.endswith(".yaml") else name
    return load_typed(HierarchyConfig, path)


def admittance_diagonals(gains: AdmittanceGains):
    """(K_m, K_d, K_p) as 6-vector diagonals from [translational, rotational] pairs."""
    return tuple(
        np.repeat(np.asarray(v, float), 3) for v in (gains.mass, gains.damping, gains.stiffness)
    )


def command_limits(robot: RobotConfig):
    """Position and velocity limits of the 18 commanded velocities, in command order."""
    joints = [robot.limit(n) for n in TORSO_JOINTS] + [
        j for j in robot.joints if j.name not in TORSO_JOINTS
    ]
    q_lo = [-np.inf, robot.base.yaw[0]] + [j.position[0] for j in joints]
    q_hi = [np.inf, robot.base.yaw[1]] + [j.position[1] for j in joints]
    v_lo = [robot.base.linear_velocity[0], robot.base.angular_velocity[0]] + [
        j.velocity[0] for j in joints
    ]
    v_hi = [robot.base.linear_velocity[1], robot.base.angular_velocity[1]] + [
        j.velocity[1] for j in joints
    ]
    return (np.array(q_lo), np.array(q_hi), np.array(v_lo), np.array(v_hi))


class Hierarchy:
    """Tasks by priority level; :meth:`levels` stacks their rows into solver levels."""

    def __init__(self, levels: list[tuple[str, list[Task]]]):
        self.names = [name for name, _ in levels]
        self.tasks = [tasks for _, tasks in levels]
        self.last_rows: dict[str, Rows] = {}
        self.guided_tasks = [t for tasks in self.tasks for t in tasks if hasattr(t, "set_guided")]
        self.barrier_tasks = [t for tasks in self.tasks for t in tasks if t.has_barrier]

    def task(self, name: str) -> Task:
        return next(t for tasks in self.tasks for t in tasks if t.name == name)

    def set_guided(self, side: str, guided: bool) -> None:
        """Hand-guiding (True) or autonomous tracking for ``side``, in every task it concerns."""
        for task in self.guided_tasks:
            task.set_guided(side, guided)

    def barrier_values(self, state: KinematicState, inputs: TaskInputs) -> np.ndarray:
        """Every CBF value h of this tick, in task order (the rows of tasks with a barrier, in
        ``last_rows`` too), without building the other tasks' rows: what a stopped controller
        still reports."""
        last = self.last_rows = {}
        for task in self.barrier_tasks:
            last[task.name] = task.rows(state, inputs)
        return self.last_barrier_values()

    def last_barrier_values(self) -> np.ndarray:
        """The CBF values h of the rows built last, in task order."""
        return np.concatenate([self.last_rows[t.name].h for t in self.barrier_tasks])

    def levels(self, state: KinematicState, inputs: TaskInputs) -> list[Level]:
        """The solver levels for this tick; each task's rows stay in ``last_rows``."""
        out = []
        last = self.last_rows = {}
        for name, tasks in zip(self.names, self.tasks, strict=True):
            rows = [task.rows(state, inputs) for task in tasks]
            for task, r in zip(tasks, rows, strict=True):
                last[task.name] = r
            costs = [r.cost for r in rows if r.cost is not None]
            extra = {"cost": np.sum(costs, axis=0) if len(costs) > 1 else costs[0]} if costs else {}
            if len(rows) == 1:
                r = rows[0]
                out.append(Level(r.A, r.lower, r.upper, name, r.weight, **extra))
            else:
                weight = 1.0
                if any(r.weight.__class__ is not float or r.weight != 1.0 for r in rows):
                    weight = np.concatenate(
                        [np.broadcast_to(r.weight, r.lower.shape) for r in rows]
                    )
                out.append(
                    Level(
                        np.concatenate([r.A for r in rows]),
                        np.concatenate([r.lower for r in rows]),
                        np.concatenate([r.upper for r in rows]),
                        name,
                        weight,
                        **extra,
                    )
                )
        return out


def build_hierarchy(
    config: HierarchyConfig,
    robot: RobotConfig,
    controller: ControllerConfig,
    point_names: tuple[str, ...],
    home_q16: np.ndarray,
    velocity_scale: float | np.ndarray = 1.0,
    base_yaw: float | None = None,
) -> Hierarchy:
    """Builds the tasks of ``config`` with the robot's limits and Table 2's parameters.

    ``home_q16`` is the posture task's default target (torso and arms); ``velocity_scale``
    shrinks the joint velocity limits, one factor for all or one per command (0 holds that
    command; the paper's Section 6.1.1 uses ±0.5 rad/s);
    ``base_yaw`` is the parked heading the posture task turns the base back to (with
    ``controller.base_heading_gain``; None: the base is only kept still).
    """
    safety = robot.safety
    thresholds = controller.self_collision_min_distance
    q_lo, q_hi, v_lo, v_hi = command_limits(robot)
    levels = []
    for level in config.levels:
        tasks: list[Task] = []
        for spec in level.tasks:
            if spec.task == "joint_limits":
                # The rate limit is the hardware's: a slower experiment does not make the joints
                # weaker. The velocity box keeps the servos' overshoot inside the limits.
                scale = velocity_scale * controller.velocity_headroom
                tasks.append(
                    JointLimits(
                        q_lo,
                        q_hi,
                        v_lo * scale,
                        v_hi * scale,
                        controller.joint_limit_gain,
                        np.maximum(-v_lo, v_hi) / controller.acceleration_time,
                        controller.period,
                        controller.tracking_lag,
                    )
                )
            elif spec.task == "tool_speed_limit":
                tasks.append(ToolSpeedLimit(spec.sides, controller.guided_max_tool_speed))
            elif spec.task == "virtual_walls":
                walls = [(w.frame, w.plane, w.points) for w in safety.walls]
                tasks.append(
                    VirtualWalls(
                        walls,
                        point_names,
                        controller.virtual_wall_min_distance,
                        controller.virtual_wall_gain,
                        controller.tracking_lag,
                        controller.cbf_margin,
                    )
                )
            elif spec.task == "self_collisions":
                pairs = [
                    (p.obstacle, p.points, getattr(thresholds, p.threshold)) for p in safety.pairs
                ]
                tasks.append(
                    SelfCollisions(
                        safety.obstacles,
                        pairs,
                        point_names,
                        controller.self_collision_gain,
                        controller.tracking_lag,
                        controller.cbf_margin,
                    )
                )
            elif spec.task in ("admittance", "hand_guiding"):
                cls = Admittance if spec.task == "admittance" else HandGuiding
                tracking = admittance_diagonals(controller.autonomous)
                guided = admittance_diagonals(controller.guided)
                tasks.append(
                    cls(
                        spec.sides,
                        {s: tracking for s in spec.sides},
                        controller.period,
                        singularity_damping=controller.singularity_damping,
                        singularity_threshold=controller.singularity_threshold,
                        guided_gains={s: guided for s in spec.sides},
                    )
                )
            else:
                tasks.append(
                    Posture(
                        spec.gain or controller.posture_gain,
                        home_q16,
                        base_yaw=base_yaw,
                        base_yaw_gain=controller.base_heading_gain,
                    )
                )
        levels.append((level.name, tasks))
    return Hierarchy(levels)
