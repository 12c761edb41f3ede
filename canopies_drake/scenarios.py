"""Typed configuration: the robot (Table 1), the controller (Table 2) and scenarios.

Every YAML file under ``configs/`` maps onto one of these dataclasses and is loaded with
:func:`canopies_drake.config.load_typed` (unknown keys rejected, errors name file and key).
A scenario names its robot and controller files relative to ``configs/``; ``--set`` overrides
(``station.time_step=0.001``) apply on top, as in Drake's hardware_sim.
"""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from canopies_drake.config import CONFIGS_DIR, ConfigError, check_interval, load_typed
from canopies_drake.joint_order import (
    ARM_JOINTS,
    COMMANDED_VELOCITIES,
    MEASURED_JOINTS,
    TORSO_JOINTS,
)
from canopies_drake.systems.human_operator import Push

INF = math.inf


@dataclass
class JointLimit:
    """Limits of one velocity-commanded joint: positions [rad or m], velocities [per s]."""

    name: str = ""
    position: list[float] = field(default_factory=lambda: [-INF, INF])
    velocity: list[float] = field(default_factory=lambda: [-INF, INF])

    def validate(self) -> None:
        check_interval(f"{self.name}.position", self.position)
        check_interval(f"{self.name}.velocity", self.velocity)
        if self.velocity[0] > 0 or self.velocity[1] < 0:
            raise ValueError(f"{self.name}.velocity: the interval must contain 0")


@dataclass
class BaseLimits:
    """Unicycle base limits: yaw [rad] (Table 1), forward speed v [m/s], turn rate ω [rad/s]."""

    yaw: list[float] = field(default_factory=lambda: [-3.14, 3.14])
    linear_velocity: list[float] = field(default_factory=lambda: [-0.5, 0.5])
    angular_velocity: list[float] = field(default_factory=lambda: [-0.5, 0.5])

    def validate(self) -> None:
        check_interval("yaw", self.yaw)
        check_interval("linear_velocity", self.linear_velocity)
        check_interval("angular_velocity", self.angular_velocity)


@dataclass
class TrackedPoint:
    """A point fixed on a robot frame, at ``offset`` (m) in that frame."""

    name: str = ""
    frame: str = ""
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self) -> None:
        if not self.name or not self.frame or len(self.offset) != 3:
            raise ValueError(f"{self.name or '?'}: expected name, frame and offset [x, y, z]")


@dataclass
class VirtualWallConfig:
    """A plane fixed in ``frame`` through three points (in that frame, m). Its normal
    (p2 − p1) × (p3 − p1) points to the allowed side; ``points`` stay on that side."""

    name: str = ""
    frame: str = "base_link"
    plane: list[list[float]] = field(default_factory=list)
    points: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if len(self.plane) != 3 or any(len(p) != 3 for p in self.plane):
            raise ValueError(f"{self.name}.plane: expected three points [[x, y, z], x3]")
        a, b, c = (np.asarray(p, float) for p in self.plane)
        if np.linalg.norm(np.cross(b - a, c - a)) < 1e-9:
            raise ValueError(f"{self.name}.plane: the three points are collinear")


@dataclass
class ObstacleConfig:
    """Something the arms keep away from: a ``point`` (points: [p]), a ``segment``
    (points: [a, b], distance to its closest point, i.e. a capsule axis) or a ``box``
    (``frame`` at its centre, full ``size`` in m; distance to its surface)."""

    name: str = ""
    kind: str = "point"
    points: list[str] = field(default_factory=list)
    frame: str = ""
    size: list[float] = field(default_factory=list)

    def validate(self) -> None:
        counts = {"point": 1, "segment": 2, "box": 0}
        if self.kind not in counts:
            raise ValueError(f"{self.name}.kind: expected point, segment or box, got {self.kind!r}")
        if len(self.points) != counts[self.kind]:
            raise ValueError(
                f"{self.name}.points: a {self.kind} needs {counts[self.kind]} tracked points"
            )
        if self.kind == "box" and (not self.frame or len(self.size) != 3 or min(self.size) <= 0):
            raise ValueError(f"{self.name}: a box needs a frame and a positive size [x, y, z]")


@dataclass
class CollisionPairsConfig:
    """One self-collision row per point of ``points``, against ``obstacle``, with the minimum
    distance named by ``threshold`` (a key of the controller's self_collision_min_distance)."""

    obstacle: str = ""
    points: list[str] = field(default_factory=list)
    threshold: str = "arm"

    def validate(self) -> None:
        if self.threshold not in ("arm", "torso", "head"):
            raise ValueError(f"{self.obstacle}.threshold: expected arm, torso or head")


@dataclass
class SafetyGeometry:
    """The points, walls and obstacles of the safety tasks (Sections 5.1.2–5.1.3)."""

    points: list[TrackedPoint] = field(default_factory=list)
    walls: list[VirtualWallConfig] = field(default_factory=list)
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    pairs: list[CollisionPairsConfig] = field(default_factory=list)

    def validate(self) -> None:
        names = [p.name for p in self.points]
        if len(set(names)) != len(names):
            raise ValueError("points: names must be unique")
        obstacles = {o.name for o in self.obstacles}
        for w in self.walls:
            for p in w.points:
                if p not in names:
                    raise ValueError(f"walls.{w.name}.points: unknown point {p!r}")
        for o in self.obstacles:
            for p in o.points:
                if p not in names:
                    raise ValueError(f"obstacles.{o.name}.points: unknown point {p!r}")
        for pair in self.pairs:
            if pair.obstacle not in obstacles:
                raise ValueError(f"pairs: unknown obstacle {pair.obstacle!r}")
            for p in pair.points:
                if p not in names:
                    raise ValueError(f"pairs.{pair.obstacle}.points: unknown point {p!r}")


@dataclass
class RobotConfig:
    """The robot's model and the limits the controller enforces (``configs/robot.yaml``).

    ``joints`` lists the torso and arm joints in the order of
    :data:`canopies_drake.joint_order.COMMANDED_VELOCITIES` (after base v, ω). ``home`` gives
    positions by joint name; joints it omits start at zero.
    """

    model_url: str = "package://canopies_drake/canopies_robot/canopies_robot.sdf"
    base: BaseLimits = field(default_factory=BaseLimits)
    joints: list[JointLimit] = field(default_factory=list)
    home: dict[str, float] = field(default_factory=dict)
    safety: SafetyGeometry = field(default_factory=SafetyGeometry)

    def validate(self) -> None:
        expected = list(TORSO_JOINTS + ARM_JOINTS["left"] + ARM_JOINTS["right"])
        names = [j.name for j in self.joints]
        if names != expected:
            raise ValueError(f"joints: expected the joints {expected} in this order, got {names}")
        for name in self.home:
            if name not in MEASURED_JOINTS:
                raise ValueError(f"home.{name}: unknown joint (known: {list(MEASURED_JOINTS)})")
        for joint in self.joints:
            q = self.home.get(joint.name, 0.0)
            lo, hi = joint.position
            if not lo <= q <= hi:
                raise ValueError(f"home.{joint.name}: {q} outside the limits [{lo}, {hi}]")

    def limit(self, name: str) -> JointLimit:
        return next(j for j in self.joints if j.name == name)


@dataclass
class AdmittanceGains:
    """Virtual mass, damping and stiffness per end effector (Section 5.2), each given as
    [translational, rotational] in (kg, N·s/m, N/m) and (kg·m², N·m·s/rad, N·m/rad)."""

    mass: list[float] = field(default_factory=lambda: [20.0, 3.0])
    damping: list[float] = field(default_factory=lambda: [253.0, 27.0])
    stiffness: list[float] = field(default_factory=lambda: [800.0, 60.0])

    def validate(self) -> None:
        for key in ("mass", "damping", "stiffness"):
            value = getattr(self, key)
            if len(value) != 2 or min(value) < 0:
                raise ValueError(f"{key}: expected [translational, rotational] >= 0, got {value}")
        if min(self.mass) <= 0 and min(self.damping) <= 0:
            raise ValueError("mass/damping: the admittance needs positive mass or damping")


@dataclass
class SelfCollisionThresholds:
    """Minimum distances [m] from an arm point to the other arm, the torso and the head."""

    arm: float = 0.2
    torso: float = 0.35
    head: float = 0.5


@dataclass
class FaultMonitorConfig:
    """The controller's fault detection and protective stop
    (:mod:`canopies_drake.hqp.faults`): ``resume_delay`` [s] of stop after the last fault
    clears; ``release_force`` [N] below which a hand-guided tool's wrench must fall before
    guided motion resumes; frozen measurements after ``frozen_ticks`` repeated samples while
    commanding more than ``frozen_min_rate`` [rad/s or m/s]; divergence when the leaky integral
    (``divergence_time_constant`` [s]) of commanded minus measured rate exceeds
    ``divergence_rad`` [rad] (revolute) or ``divergence_m`` [m] (base v, torso lift); overspeed
    when a hand-guided tool is measured faster than ``overspeed_factor`` times its speed cap,
    its speed low-passed with ``overspeed_time_constant`` [s]."""

    resume_delay: float = 0.5
    release_force: float = 5.0
    frozen_ticks: int = 5
    frozen_min_rate: float = 0.01
    divergence_time_constant: float = 0.2
    divergence_rad: float = 0.05
    divergence_m: float = 0.02
    overspeed_factor: float = 1.1
    overspeed_time_constant: float = 0.03

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{f.name}: expected a positive finite number, got {value}")


@dataclass
class ControllerConfig:
    """HQP controller parameters (``configs/controller.yaml``, Table 2 of the paper).

    Gains φ are in 1/s: a CBF row reads ``dh/dt >= -φ h``. ``posture_gain`` is K_jc for the
    torso and arm joints (16 entries, in command order after the base).
    ``singularity_damping`` (not in the paper) is λ of the damped least squares of hand-guided
    tools, in m/s of tool velocity per unit joint rate (:mod:`canopies_drake.hqp.tasks`; 0: exact),
    and the largest λ of a tracking tool whose arm Jacobian's smallest singular value is below
    ``singularity_threshold`` (0: tracking tools always exact).
    ``base_heading_gain`` (not in the paper) [1/s] turns the base back to its parked heading at
    the posture level (:class:`canopies_drake.hqp.tasks.Posture`; 0: only kept still).
    ``acceleration_time`` (not in the paper) [s]: every command's rate limit is its velocity
    limit over this time (:class:`canopies_drake.hqp.limits.JointLimits`, which bounds each
    joint's speed toward its limits to what it can shed at that rate). ``tracking_lag`` (not in
    the paper) [s]: the servos' lag, ahead of which every CBF is enforced.
    ``guided_max_tool_speed`` (not in the paper) [m/s]: a hand-guided tool's speed cap, ISO
    10218-1's 0.25 m/s (:class:`canopies_drake.hqp.limits.ToolSpeedLimit`). ``faults``: the
    fault detection and protective stop.
    """

    period: float = 0.01
    joint_limit_gain: float = 10.0
    virtual_wall_gain: float = 5.0
    virtual_wall_min_distance: float = 0.3
    self_collision_gain: float = 10.0
    self_collision_min_distance: SelfCollisionThresholds = field(
        default_factory=SelfCollisionThresholds
    )
    autonomous: AdmittanceGains = field(default_factory=AdmittanceGains)
    guided: AdmittanceGains = field(default_factory=lambda: AdmittanceGains(stiffness=[0.0, 0.0]))
    posture_gain: list[float] = field(default_factory=lambda: [2.0, 0.5] + [10.0] * 14)
    base_heading_gain: float = 0.5
    singularity_damping: float = 0.01
    singularity_threshold: float = 0.02
    acceleration_time: float = 0.2
    tracking_lag: float = 0.03
    guided_max_tool_speed: float = 0.25
    faults: FaultMonitorConfig = field(default_factory=FaultMonitorConfig)

    def validate(self) -> None:
        for key in ("acceleration_time", "guided_max_tool_speed"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key}: expected a positive finite number, got {value}")
        if not (math.isfinite(self.tracking_lag) and self.tracking_lag >= 0):
            raise ValueError(f"tracking_lag: expected a time >= 0 in s, got {self.tracking_lag}")
        if not self.singularity_damping >= 0:
            raise ValueError(
                "singularity_damping: expected λ >= 0 [m/s per rad/s], "
                f"got {self.singularity_damping}"
            )
        if not self.singularity_threshold >= 0:
            raise ValueError(
                "singularity_threshold: expected a smallest singular value >= 0, "
                f"got {self.singularity_threshold}"
            )
        if not self.period > 0:
            raise ValueError(f"period: expected a positive time in seconds, got {self.period}")
        for key in ("joint_limit_gain", "virtual_wall_gain", "self_collision_gain"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key}: expected a positive gain [1/s], got {getattr(self, key)}")
        if not self.base_heading_gain >= 0:
            raise ValueError(
                f"base_heading_gain: expected >= 0 [1/s], got {self.base_heading_gain}"
            )
        if len(self.posture_gain) != 16:
            raise ValueError(f"posture_gain: expected 16 gains, got {len(self.posture_gain)}")
        if self.guided.stiffness != [0.0, 0.0]:
            raise ValueError("guided.stiffness: hand-guiding needs zero stiffness [0, 0]")


@dataclass
class ServoGains:
    """The robot's internal joint servos, [kp, kd] per joint group (N·m/rad, N·m·s/rad or
    N/m, N·s/m). Velocity-commanded joints track torque = kp (q_ref − q) + kd (v_cmd − v), with
    q_ref the integral of the command held within ``max_tracking_error`` (rad or m) of q, as a
    velocity-controlled robot's drives do; head and tool joints track position commands."""

    base: list[float] = field(default_factory=lambda: [1.0e5, 2.0e4])
    base_yaw: list[float] = field(default_factory=lambda: [4.0e4, 8.0e3])
    torso: list[float] = field(default_factory=lambda: [1.0e5, 4.0e3])
    arm: list[float] = field(default_factory=lambda: [4.0e3, 150.0])
    head: list[float] = field(default_factory=lambda: [50.0, 2.0])
    tool: list[float] = field(default_factory=lambda: [200.0, 5.0])
    max_tracking_error: float = 0.05

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, list) else [value]
            if (isinstance(value, list) and len(value) != 2) or min(values) <= 0:
                raise ValueError(f"{f.name}: expected positive [kp, kd], got {value}")


@dataclass
class WristFTConfig:
    """Simulated wrist F/T sensors: constant bias [N, N·m] (order f, τ) and white noise."""

    bias: list[float] = field(default_factory=lambda: [0.0] * 6)
    force_noise_std: float = 0.0
    torque_noise_std: float = 0.0
    sample_period: float = 0.001
    seed: int = 0

    def validate(self) -> None:
        if len(self.bias) != 6:
            raise ValueError(f"bias: expected 6 numbers [fx fy fz tx ty tz], got {self.bias}")
        if self.force_noise_std < 0 or self.torque_noise_std < 0:
            raise ValueError("force_noise_std/torque_noise_std: expected >= 0")
        if not self.sample_period > 0:
            raise ValueError(f"sample_period: expected > 0 s, got {self.sample_period}")


@dataclass
class StationConfig:
    """The simulated station: plant time step [s], contact approximation (SAP family), servos,
    F/T sensors, and the natural frequency [rad/s] of the bunches' vine and gripper springs."""

    time_step: float = 0.01
    contact_approximation: str = "lagged"
    servo: ServoGains = field(default_factory=ServoGains)
    wrist_ft: WristFTConfig = field(default_factory=WristFTConfig)
    attachment_frequency: float = 60.0
    grasp_capture_radius: float = 0.04

    def validate(self) -> None:
        if not 0 < self.time_step <= 0.01:
            raise ValueError(f"time_step: expected 0 < time_step <= 0.01 s, got {self.time_step}")
        allowed = ("sap", "similar", "lagged")
        if self.contact_approximation not in allowed:
            raise ValueError(
                f"contact_approximation: expected one of {allowed} (SAP family), "
                f"got {self.contact_approximation!r}"
            )
        if not 0 < self.attachment_frequency * self.time_step <= 1.0:
            raise ValueError(
                "attachment_frequency: expected 0 < frequency [rad/s] x time_step <= 1 "
                f"(a spring period of at least 2π steps), got {self.attachment_frequency} x "
                f"{self.time_step}"
            )


@dataclass
class BunchConfig:
    """One grape bunch: where its peduncle meets the cane (W, m), its mass [kg], and whether a
    leaf hides the peduncle from the robot's side."""

    name: str = "bunch"
    peduncle_top: list[float] = field(default_factory=lambda: [0.0, 0.8, 1.65])
    mass: float = 0.3
    occluded: bool = False

    def validate(self) -> None:
        if len(self.peduncle_top) != 3:
            raise ValueError(f"{self.name}.peduncle_top: expected [x, y, z] in m")
        if not 0.05 <= self.mass <= 2.0:
            raise ValueError(f"{self.name}.mass: expected 0.05..2 kg, got {self.mass}")


@dataclass
class RandomBunches:
    """Seeded random bunches along the cane, added after the listed ones: ``count`` bunches
    with the peduncle top at a uniform x in ``x_range`` (W, m), ``depth_range`` [m] below the
    cane, a uniform mass in ``mass_range`` [kg], hidden behind a leaf with probability
    ``occluded_probability``, and at least ``min_spacing`` [m] (along x) from every other
    bunch. ``seed`` also jitters the canopy's leaves. The same seed gives the same row."""

    count: int = 0
    seed: int = 0
    x_range: list[float] = field(default_factory=lambda: [0.0, 0.6])
    depth_range: list[float] = field(default_factory=lambda: [0.08, 0.14])
    mass_range: list[float] = field(default_factory=lambda: [0.2, 0.45])
    occluded_probability: float = 0.0
    min_spacing: float = 0.2

    def validate(self) -> None:
        if self.count < 0:
            raise ValueError(f"count: expected a number of bunches >= 0, got {self.count}")
        for key in ("x_range", "depth_range", "mass_range"):
            lo_hi = getattr(self, key)
            if len(lo_hi) != 2 or not lo_hi[0] <= lo_hi[1]:
                raise ValueError(f"{key}: expected [low, high] with low <= high, got {lo_hi}")
        if not self.depth_range[0] > 0:
            raise ValueError(
                f"depth_range: expected depths > 0 m below the cane, got {self.depth_range}"
            )
        if not (0.05 <= self.mass_range[0] and self.mass_range[1] <= 2.0):
            raise ValueError(f"mass_range: expected masses in 0.05..2 kg, got {self.mass_range}")
        if not 0 <= self.occluded_probability <= 1:
            raise ValueError(
                f"occluded_probability: expected 0..1, got {self.occluded_probability}"
            )
        if not self.min_spacing >= 0:
            raise ValueError(f"min_spacing: expected >= 0 m, got {self.min_spacing}")


@dataclass
class VineyardConfig:
    """A pergola row along W's x axis: posts at ``post_y``, the fruiting cane at
    (``cane_y``, ``cane_height``), a leaf canopy above it, and the bunches: the listed
    ``bunches`` and the seeded ``random_bunches`` (:meth:`layout` gives them all)."""

    post_xs: list[float] = field(default_factory=lambda: [-1.5, 1.5])
    post_y: float = 1.1
    post_height: float = 2.1
    cane_y: float = 0.8
    cane_height: float = 1.8
    bunches: list[BunchConfig] = field(default_factory=list)
    random_bunches: RandomBunches = field(default_factory=RandomBunches)

    def layout(self) -> list[BunchConfig]:
        """Every bunch of the row: the listed ones, then ``random_bunches`` (named
        ``random_0``, ``random_1``, ...), drawn from its seed, so the same config gives the
        same row. Raises ValueError when they cannot be spaced as asked."""
        spec = self.random_bunches
        bunches = list(self.bunches)
        if spec.count == 0:
            return bunches
        rng = np.random.default_rng(spec.seed)
        listed = [b.peduncle_top[0] for b in bunches]
        for _ in range(1000):  # draw whole rows until one is spaced as asked
            xs = rng.uniform(*spec.x_range, size=spec.count)
            every = np.concatenate((listed, xs))
            gaps = np.abs(every[:, None] - every[None, :])
            np.fill_diagonal(gaps, np.inf)
            if len(every) < 2 or gaps.min() >= spec.min_spacing:
                break
        else:
            raise ValueError(
                f"random_bunches: cannot place {spec.count} bunches {spec.min_spacing} m "
                f"apart in x_range {spec.x_range} beside the listed ones; widen x_range, "
                "lower min_spacing or count"
            )
        for i, x in enumerate(sorted(float(x) for x in xs)):
            depth = float(rng.uniform(*spec.depth_range))
            bunches.append(
                BunchConfig(
                    name=f"random_{i}",
                    peduncle_top=[x, self.cane_y, self.cane_height - depth],
                    mass=round(float(rng.uniform(*spec.mass_range)), 3),
                    occluded=bool(rng.uniform() < spec.occluded_probability),
                )
            )
        return bunches

    def validate(self) -> None:
        names = [b.name for b in self.layout()]
        if len(set(names)) != len(names):
            raise ValueError(f"bunches: names must be unique, got {names}")
        for b in self.bunches:
            if b.peduncle_top[2] > self.cane_height:
                raise ValueError(f"bunches.{b.name}.peduncle_top: above the cane")


@dataclass
class HarvestConfig:
    """Parameters of the harvest FSM (m, s). Box poses are in the base frame B."""

    pre_grasp_distance: float = 0.12
    view_distance: float = 0.22
    #: Time for the head to turn to the row before the first head-camera detection [s].
    head_settle_time: float = 1.5
    perception_timeout: float = 3.0
    motion_timeout: float = 20.0
    grip_time: float = 0.8
    cut_time: float = 0.8
    release_time: float = 1.0
    no_contact_time: float = 3.0
    guided_timeout: float = 120.0
    box_pre_release_B: list[float] = field(default_factory=lambda: [0.30, 0.0, 0.98])
    box_release_B: list[float] = field(default_factory=lambda: [0.30, 0.0, 0.82])
    #: Head [pan, tilt] (rad) while harvesting; empty: aim the head camera at the bunches.
    head_position: list[float] = field(default_factory=list)

    def validate(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not value > 0:
                raise ValueError(f"{f.name}: expected a positive number, got {value}")
        if len(self.head_position) not in (0, 2):
            raise ValueError("head_position: expected [] or [pan, tilt] in rad")
        for key in ("box_pre_release_B", "box_release_B"):
            if len(getattr(self, key)) != 3:
                raise ValueError(f"{key}: expected [x, y, z] in the base frame, m")


@dataclass
class LabConfig:
    """The laboratory experiments of Section 6.1 (``experiment: lab``): ``kind`` is ``safety``
    (6.1.1: a sinusoidal joint motion at the lowest level against the safety tasks),
    ``hand_guiding`` (6.1.2: scripted pushes on a hand-guided tool) or ``posture`` (6.1.3:
    pushes and releases under the admittance, with or without the posture level). ``guided``
    lists the arms in hand-guiding mode; ``pushes`` are the operator's scripted pushes;
    ``held`` names commanded velocities (:data:`canopies_drake.joint_order.COMMANDED_VELOCITIES`)
    whose limits are zero for the run, as for a robot clamped on the bench."""

    kind: str = "safety"
    guided: list[str] = field(default_factory=list)
    pushes: list[Push] = field(default_factory=list)
    held: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if self.kind not in ("safety", "hand_guiding", "posture"):
            raise ValueError(f"kind: expected safety, hand_guiding or posture, got {self.kind!r}")
        for side in self.guided:
            if side not in ("left", "right"):
                raise ValueError(f"guided: unknown arm {side!r}, expected left or right")
        for name in self.held:
            if name not in COMMANDED_VELOCITIES:
                raise ValueError(
                    f"held: unknown commanded velocity {name!r}, expected one of "
                    f"{', '.join(COMMANDED_VELOCITIES)}"
                )


@dataclass
class Scenario:
    """One runnable experiment (``configs/scenarios/NAME.yaml``)."""

    #: ``hold`` (the station at home, zero commands), ``harvest`` (the whole architecture) or
    #: ``lab`` (Section 6.1's validations: controller, filters and scripted pushes, no FSM).
    experiment: str = "hold"
    robot_config: str = "robot.yaml"
    controller_config: str = "controller.yaml"
    duration: float = 2.0
    initial_base_pose: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    station: StationConfig = field(default_factory=StationConfig)
    vineyard: VineyardConfig = field(default_factory=VineyardConfig)
    recording_fps: float = 32.0
    #: The controller's hierarchy (a file of configs/hierarchies) and velocity-limit scale.
    hierarchy: str = "figure11_admittance_posture"
    velocity_scale: float = 1.0
    harvest: HarvestConfig = field(default_factory=HarvestConfig)
    #: "rendered" (RgbdSensor label and depth images) or "scripted" (ground truth + flags).
    perception: str = "rendered"
    lab: LabConfig = field(default_factory=LabConfig)

    def validate(self) -> None:
        if not self.duration > 0:
            raise ValueError(f"duration: expected a positive time in s, got {self.duration}")
        if len(self.initial_base_pose) != 3:
            raise ValueError("initial_base_pose: expected [x, y, yaw] in m, m, rad")
        if not self.recording_fps > 0:
            raise ValueError(f"recording_fps: expected > 0, got {self.recording_fps}")
        if self.experiment not in ("hold", "harvest", "lab"):
            raise ValueError(f"experiment: expected hold, harvest or lab, got {self.experiment!r}")
        if self.perception not in ("rendered", "scripted"):
            raise ValueError(f"perception: expected rendered or scripted, got {self.perception!r}")
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale: expected 0 < scale <= 1, got {self.velocity_scale}")


def load_robot_config(filename: str | Path = CONFIGS_DIR / "robot.yaml") -> RobotConfig:
    return load_typed(RobotConfig, filename)


def load_controller_config(
    filename: str | Path = CONFIGS_DIR / "controller.yaml",
) -> ControllerConfig:
    return load_typed(ControllerConfig, filename)


def scenario_path(name: str) -> Path:
    """Path of the scenario called ``name`` (a file path is accepted as is)."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        return path
    path = CONFIGS_DIR / "scenarios" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (CONFIGS_DIR / "scenarios").glob("*.yaml"))
        raise ConfigError(f"{path}: unknown scenario {name!r} (known: {', '.join(known)})")
    return path


def load_scenario(name: str, overrides: list[str] = ()) -> Scenario:
    return load_typed(Scenario, scenario_path(name), overrides=overrides)


def resolve(scenario: Scenario) -> tuple[RobotConfig, ControllerConfig]:
    """Loads the robot and controller files a scenario names (relative to ``configs/``)."""
    return (
        load_robot_config(CONFIGS_DIR / scenario.robot_config),
        load_controller_config(CONFIGS_DIR / scenario.controller_config),
    )
