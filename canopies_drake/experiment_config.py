"""What a scenario's experiment runs: the harvest FSM, the simulated operator and its scripted
pushes, and the laboratory experiments of Section 6.1."""

import math
from dataclasses import dataclass, field

import numpy as np

from canopies_drake.joint_order import COMMANDED_VELOCITIES, SIDES
from canopies_drake.validation import (
    MAX_DISTANCE,
    MAX_FORCE,
    MAX_TIME,
    MAX_TORQUE,
    require_in,
    require_integer,
    require_range,
    require_time,
    require_vector,
)


@dataclass
class HarvestConfig:
    """Parameters of the harvest FSM (m, s). Box poses are in the base frame B. ``period``
    [s]: the FSM's update period.

    Wrist-camera retry (:mod:`canopies_drake.systems.harvest_fsm`): ``views`` lists the
    viewpoints tried in order, each [azimuth, elevation] in degrees from the straight-on line
    of sight (horizontal, from the torso axis to the peduncle): elevation > 0 looks down from
    above, azimuth > 0 turns the line of sight toward the base's forward axis x_B (the camera
    moves back along the row; mirrored for the two arms). The wrist camera sits
    ``view_distance`` from the aimed peduncle point, its optical centre at ``wrist_camera_T``
    in the TCP frame T (the robot model's ``{side}_wrist_camera_optical``; its optical axis is
    T's z). A viewpoint is reachable when its TCP goal is at most ``view_reach`` from the
    torso axis horizontally and ``view_height`` [low, high] above the base (the parked-base
    envelope of the model's arms), and its motion ends within ``motion_timeout``.

    ``held`` names commanded velocities (:data:`canopies_drake.joint_order.COMMANDED_VELOCITIES`)
    whose limits are zero while harvesting. By default the base's (v, ω): the base stays parked
    at its harvest stop while the torso and arms work, as a field robot's does. ``[]`` gives the
    paper's whole-body motion, where the base joins every task whenever an arm or torso limit
    binds; its drift then accumulates from bunch to bunch (measured in random rows: 0.3 m back
    and 0.7-1.7 rad of turn after two bunches, the next bunch at the edge of the arms'
    reach, 48-115 s guided phases, a bunch out of the head's pan range).
    """

    period: float = 0.02
    pre_grasp_distance: float = 0.12
    view_distance: float = 0.40
    views: list[list[float]] = field(
        default_factory=lambda: [
            [0.0, 0.0],
            [0.0, 20.0],
            [0.0, 35.0],
            [30.0, 0.0],
            [-30.0, 0.0],
            [0.0, -15.0],
        ]
    )
    wrist_camera_T: list[float] = field(default_factory=lambda: [0.075, 0.0, -0.21])
    view_reach: float = 1.1
    view_height: list[float] = field(default_factory=lambda: [0.9, 1.75])
    held: list[str] = field(default_factory=lambda: ["base_v", "base_omega"])
    #: Time for the head to turn to the row before the first head-camera detection [s].
    head_settle_time: float = 1.5
    perception_timeout: float = 3.0
    motion_timeout: float = 20.0
    grip_time: float = 0.8
    cut_time: float = 0.8
    release_time: float = 1.0
    no_contact_time: float = 3.0
    #: How far [m] the operator must have moved the tool before a contact counts as theirs
    #: (the no-contact timer then starts at the let-go); a wrench transient as the arm
    #: settles into guided mode ended one field run's guided phase before the operator came.
    guided_min_travel: float = 0.02
    guided_timeout: float = 120.0
    #: Help requests for one bunch before it is skipped (each guided phase lasts at most
    #: ``guided_timeout``).
    help_attempts: int = 2
    #: Head-camera detections that find no bunch left before the row counts as done: a
    #: detector misses a bunch now and then (``perception_model.miss_probability``).
    detect_attempts: int = 3
    box_pre_release_B: list[float] = field(default_factory=lambda: [0.30, 0.0, 0.98])
    box_release_B: list[float] = field(default_factory=lambda: [0.30, 0.0, 0.82])
    #: Head [pan, tilt] (rad) while harvesting; empty: aim the head camera at the bunches.
    head_position: list[float] = field(default_factory=list)

    def validate(self) -> None:
        require_in("period", self.period, 0.0, 1.0, "s", open_low=True)
        for key, high in (
            ("pre_grasp_distance", 1.0),
            ("guided_min_travel", 1.0),
            ("view_distance", 2.0),
            ("view_reach", 3.0),
        ):
            require_in(key, getattr(self, key), 0.0, high, "m", open_low=True)
        for key in (
            "head_settle_time",
            "perception_timeout",
            "motion_timeout",
            "grip_time",
            "cut_time",
            "release_time",
            "no_contact_time",
            "guided_timeout",
        ):
            require_time(key, getattr(self, key), positive=True)
        require_integer("help_attempts", self.help_attempts, 1, 100, "requests per bunch")
        require_integer("detect_attempts", self.detect_attempts, 1, 100, "detections")
        pan_tilt = (-math.pi, math.pi, "rad")
        require_vector("head_position", self.head_position, (0, 2), *pan_tilt, form="[pan, tilt]")
        for key in ("box_pre_release_B", "box_release_B"):
            require_vector(key, getattr(self, key), 3, -2.0, 2.0, "m in B", form="[x, y, z]")
        for i, view in enumerate(self.views):
            if len(view) != 2 or not all(math.isfinite(a) and abs(a) < 90 for a in view):
                raise ValueError(
                    f"views[{i}]: expected [azimuth, elevation] in degrees, each within ±90, "
                    f"got {view}"
                )
        camera = self.wrist_camera_T
        require_vector("wrist_camera_T", camera, 3, -0.5, 0.5, "m in T", form="[x, y, z]")
        if not self.view_distance + camera[2] > 0:
            raise ValueError(
                f"view_distance: expected more than the camera's {-camera[2]} m "
                f"behind the TCP (the tool would reach past the peduncle), got {self.view_distance}"
            )
        require_range("view_height", self.view_height, 0.0, 5.0, "m above the base", strict=True)
        _check_held(self.held)


@dataclass
class OperatorConfig:
    """How the simulated operator guides a tool
    (:class:`canopies_drake.systems.human_operator.HumanOperator`).

    ``reaction_delay`` [s]: from the help request to the grab. ``stiffness`` [N/m],
    ``damping`` [N·s/m], ``max_force`` [N]: the bounded spring–damper toward the target.
    ``tolerance`` [m], ``release_speed`` [m/s], ``release_hold`` [s]: the operator lets go after
    the tool has been within ``tolerance`` of the target and slower than ``release_speed`` for
    ``release_hold``.
    """

    reaction_delay: float = 2.0
    stiffness: float = 60.0
    damping: float = 20.0
    max_force: float = 15.0
    tolerance: float = 0.015
    release_speed: float = 0.02
    release_hold: float = 0.3

    def validate(self) -> None:
        for key in ("reaction_delay", "release_hold"):
            require_time(key, getattr(self, key))
        # A person pulls with at most a few hundred N; beyond, the numbers are a unit slip.
        for key, high, unit in (
            ("damping", 1e4, "N·s/m"),
            ("stiffness", 1e4, "N/m"),
            ("max_force", MAX_FORCE, "N"),
            ("tolerance", 1.0, "m"),
            ("release_speed", 10.0, "m/s"),
        ):
            require_in(key, getattr(self, key), 0.0, high, unit, open_low=key != "damping")


@dataclass
class Push:
    """A scripted push on ``side``'s tool at its TCP over [t_start, t_end) (simulation time, s):
    force ``force_W`` [N] and torque ``torque_W`` [N·m], both in W. With ``toward_W`` (a point
    in W, m) the operator instead pulls the tool toward that point with the guidance law
    (stiffness, damping, ``max_force`` of :class:`OperatorConfig`), the way a person pushes a
    tool at something: when a constraint stops the tool, the pull keeps pointing into it."""

    t_start: float = 0.0
    t_end: float = 0.0
    side: str = "right"
    force_W: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    torque_W: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    toward_W: list[float] = field(default_factory=list)

    def validate(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"side: expected one of {SIDES}, got {self.side!r}")
        require_time("t_start", self.t_start)
        require_in("t_end", self.t_end, self.t_start, MAX_TIME, "s (t_start..)")
        require_vector("force_W", self.force_W, 3, -MAX_FORCE, MAX_FORCE, "N", form="[x, y, z]")
        torque = (-MAX_TORQUE, MAX_TORQUE, "N·m")
        require_vector("torque_W", self.torque_W, 3, *torque, form="[x, y, z]")
        far = (-MAX_DISTANCE, MAX_DISTANCE, "m")
        require_vector("toward_W", self.toward_W, (0, 3), *far, form="[] or a point [x, y, z] in W")

    def wrench(self) -> np.ndarray:
        """[f; τ] (6)."""
        return np.concatenate((np.asarray(self.force_W, float), np.asarray(self.torque_W, float)))


def _check_held(names) -> None:
    for name in names:
        if name not in COMMANDED_VELOCITIES:
            raise ValueError(
                f"held: unknown commanded velocity {name!r}, expected one of "
                f"{', '.join(COMMANDED_VELOCITIES)}"
            )


@dataclass
class LabConfig:
    """The laboratory experiments of Section 6.1 (``experiment: lab``): ``kind`` is ``safety``
    (6.1.1: a sinusoidal joint motion at the lowest level against the safety tasks),
    ``hand_guiding`` (6.1.2: scripted pushes on a hand-guided tool) or ``posture`` (6.1.3:
    pushes and releases under the admittance, with or without the posture level). ``guided``
    lists the arms in hand-guiding mode; ``pushes`` are the operator's scripted pushes, and
    ``operator`` the guidance law of those ``toward_W`` a point (a lab operator leans in
    harder than one guiding a tool to a peduncle: 150 N/m up to 30 N); ``held`` names
    commanded velocities (:data:`canopies_drake.joint_order.COMMANDED_VELOCITIES`) whose limits
    are zero for the run, as for a robot clamped on the bench."""

    kind: str = "safety"
    guided: list[str] = field(default_factory=list)
    pushes: list[Push] = field(default_factory=list)
    operator: OperatorConfig = field(
        default_factory=lambda: OperatorConfig(stiffness=150.0, max_force=30.0)
    )
    held: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if self.kind not in ("safety", "hand_guiding", "posture"):
            raise ValueError(f"kind: expected safety, hand_guiding or posture, got {self.kind!r}")
        for side in self.guided:
            if side not in ("left", "right"):
                raise ValueError(f"guided: unknown arm {side!r}, expected left or right")
        _check_held(self.held)
