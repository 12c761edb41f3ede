"""Typed configuration: the robot (Table 1), the controller (Table 2) and scenarios.

Every YAML file under ``configs/`` maps onto one of these dataclasses and is loaded with
:func:`canopies_drake.config.load_typed` (unknown keys rejected, errors name file and key).
A scenario names its robot and controller files relative to ``configs/``; ``--set`` overrides
(``station.time_step=0.001``) apply on top, as in Drake's hardware_sim.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from canopies_drake.config import CONFIGS_DIR, ConfigError, check_interval, load_typed
from canopies_drake.joint_order import (
    ARM_JOINTS,
    COMMANDED_VELOCITIES,
    MEASURED_JOINTS,
    SIDES,
    TORSO_JOINTS,
)
from canopies_drake.validation import (
    MAX_BUNCHES,
    MAX_DISTANCE,
    MAX_FORCE,
    MAX_PIXELS,
    MAX_TIME,
    MAX_TORQUE,
    require,
    require_in,
    require_integer,
    require_range,
    require_seed,
    require_time,
    require_vector,
)

INF = math.inf

#: The rendered cameras, each an optical frame of the robot model
#: (:data:`canopies_drake.systems.perception.CAMERA_FRAMES`).
CAMERAS = ("head", "left_wrist", "right_wrist")


@dataclass
class JointLimit:
    """Limits of one velocity-commanded joint: positions [rad or m], velocities [per s];
    ±inf for none."""

    #: ±inf is a joint without that limit (config.load_typed refuses it elsewhere).
    INFINITE_OK = ("position", "velocity")

    name: str = ""
    position: list[float] = field(default_factory=lambda: [-INF, INF])
    velocity: list[float] = field(default_factory=lambda: [-INF, INF])

    def validate(self) -> None:
        check_interval(f"{self.name}.position", self.position)
        check_interval(f"{self.name}.velocity", self.velocity)
        if self.velocity[0] > 0 or self.velocity[1] < 0:
            raise ValueError(
                f"{self.name}.velocity: expected an interval that contains 0, got {self.velocity}"
            )


@dataclass
class BaseLimits:
    """Unicycle base limits: yaw [rad] (Table 1), forward speed v [m/s], turn rate ω [rad/s]."""

    yaw: list[float] = field(default_factory=lambda: [-3.14, 3.14])
    linear_velocity: list[float] = field(default_factory=lambda: [-0.5, 0.5])
    angular_velocity: list[float] = field(default_factory=lambda: [-0.5, 0.5])

    def validate(self) -> None:
        require_range("yaw", self.yaw, -2 * math.pi, 2 * math.pi, "rad")
        for key, unit in (("linear_velocity", "m/s"), ("angular_velocity", "rad/s")):
            interval = getattr(self, key)
            require_range(key, interval, -10.0, 10.0, unit)
            if interval[0] > 0 or interval[1] < 0:
                raise ValueError(f"{key}: expected an interval that contains 0, got {interval}")


@dataclass
class TrackedPoint:
    """A point fixed on a robot frame, at ``offset`` (m) in that frame."""

    name: str = ""
    frame: str = ""
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    def validate(self) -> None:
        if not self.name or not self.frame:
            raise ValueError(f"{self.name or '?'}: expected a name and a frame")
        require_vector(f"{self.name}.offset", self.offset, 3, -2.0, 2.0, "m", form="[x, y, z]")


@dataclass
class VirtualWallConfig:
    """A plane fixed in ``frame`` through three points (in that frame, m). Its normal
    (p2 − p1) × (p3 − p1) points to the allowed side; ``points`` stay on that side."""

    name: str = ""
    frame: str = "base_link"
    plane: list[list[float]] = field(default_factory=list)
    points: list[str] = field(default_factory=list)

    def validate(self) -> None:
        if len(self.plane) != 3:
            raise ValueError(f"{self.name}.plane: expected three points [[x, y, z], x3]")
        for i, point in enumerate(self.plane):
            require_vector(f"{self.name}.plane[{i}]", point, 3, -5.0, 5.0, "m", form="[x, y, z]")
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
        if self.kind == "box":
            if not self.frame:
                raise ValueError(f"{self.name}.frame: expected the frame at the box's centre")
            require_vector(f"{self.name}.size", self.size, 3, 0.0, 5.0, "m", open_low=True)
        elif self.size:
            raise ValueError(f"{self.name}.size: expected [] (only a box has a size)")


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
        limits = {j.name: j.position for j in self.joints} | {"base_yaw": self.base.yaw}
        for name, q in self.home.items():
            if name not in MEASURED_JOINTS:
                raise ValueError(f"home.{name}: unknown joint (known: {list(MEASURED_JOINTS)})")
            lo, hi = limits.get(name, [-MAX_DISTANCE, MAX_DISTANCE])
            require(f"home.{name}", q, lo <= q <= hi, f"a position within the limits [{lo}, {hi}]")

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
        # Beyond 1e6 a gain is a unit slip: Table 2's are 3..800.
        for key in ("mass", "damping", "stiffness"):
            require_vector(key, getattr(self, key), 2, 0.0, 1e6, form="[translational, rotational]")
        if min(self.mass) <= 0 and min(self.damping) <= 0:
            raise ValueError(
                "mass/damping: expected a positive mass or damping, got "
                f"{self.mass}, {self.damping}"
            )


@dataclass
class SelfCollisionThresholds:
    """Minimum distances [m] from an arm point to the other arm, the torso and the head."""

    arm: float = 0.2
    torso: float = 0.35
    head: float = 0.5

    def validate(self) -> None:
        for key in ("arm", "torso", "head"):
            require_in(key, getattr(self, key), 0.0, 2.0, "m")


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
        require_time("resume_delay", self.resume_delay, positive=True)
        require_in("release_force", self.release_force, 0.0, MAX_FORCE, "N", open_low=True)
        require_integer("frozen_ticks", self.frozen_ticks, 1, 1000, "ticks")
        require_in("frozen_min_rate", self.frozen_min_rate, 0.0, 10.0, "rad/s", open_low=True)
        for key in ("divergence_time_constant", "overspeed_time_constant"):
            require_in(key, getattr(self, key), 0.0, 10.0, "s", open_low=True)
        require_in("divergence_rad", self.divergence_rad, 0.0, math.pi, "rad", open_low=True)
        require_in("divergence_m", self.divergence_m, 0.0, 1.0, "m", open_low=True)
        require_in("overspeed_factor", self.overspeed_factor, 1.0, 10.0, "x the speed cap")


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
    the paper) [s]: the servos' lag, ahead of which every CBF is enforced; ``cbf_margin`` (not
    in the paper) [m]: how far inside their thresholds the distance CBFs are enforced, for the
    servos' tracking error (:func:`canopies_drake.hqp.tasks._barrier_bound`);
    ``velocity_headroom`` (not in the paper): the commands stay within this fraction of the
    velocity limits, for the servos' overshoot when they catch up after accelerating (the
    torso lift's measured speed reached 1.077x its limit under a command at the limit).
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
    cbf_margin: float = 0.0015
    velocity_headroom: float = 0.95
    guided_max_tool_speed: float = 0.25
    faults: FaultMonitorConfig = field(default_factory=FaultMonitorConfig)

    def validate(self) -> None:
        require_in("period", self.period, 0.0, 0.1, "s", open_low=True)
        # A sampled gain k with k x period > 1 overshoots in one tick (a CBF's h changes sign).
        top, per = 1.0 / self.period, f"1/s (gain x period <= 1, period {self.period} s)"
        for key in ("joint_limit_gain", "virtual_wall_gain", "self_collision_gain"):
            require_in(key, getattr(self, key), 0.0, top, per, open_low=True)
        require_in("base_heading_gain", self.base_heading_gain, 0.0, top, per)
        require_vector("posture_gain", self.posture_gain, 16, 0.0, top, per)
        require_in("virtual_wall_min_distance", self.virtual_wall_min_distance, 0.0, 2.0, "m")
        require_in("singularity_damping", self.singularity_damping, 0.0, 1.0, "m/s per rad/s")
        require_in("singularity_threshold", self.singularity_threshold, 0.0, 1.0)
        require_in("acceleration_time", self.acceleration_time, 0.0, 10.0, "s", open_low=True)
        require_in("tracking_lag", self.tracking_lag, 0.0, 1.0, "s")
        require_in("cbf_margin", self.cbf_margin, 0.0, 0.05, "m")
        require_in("velocity_headroom", self.velocity_headroom, 0.5, 1.0)
        speed = self.guided_max_tool_speed
        require_in("guided_max_tool_speed", speed, 0.0, 2.0, "m/s", open_low=True)
        if self.guided.stiffness != [0.0, 0.0]:
            raise ValueError(
                f"guided.stiffness: expected [0, 0] (hand-guiding), got {self.guided.stiffness}"
            )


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
        # Beyond 1e8 a gain is a unit slip: the stiffest here (the base's kp) is 1e5.
        for key in ("base", "base_yaw", "torso", "arm", "head", "tool"):
            require_vector(key, getattr(self, key), 2, 0.0, 1e8, form="[kp, kd]", open_low=True)
        error = self.max_tracking_error
        require_in("max_tracking_error", error, 0.0, 1.0, "rad or m", open_low=True)


@dataclass
class WristFTConfig:
    """Simulated wrist F/T sensors: constant bias [N, N·m] (order f, τ) and white noise."""

    bias: list[float] = field(default_factory=lambda: [0.0] * 6)
    force_noise_std: float = 0.0
    torque_noise_std: float = 0.0
    sample_period: float = 0.001
    seed: int = 0

    def validate(self) -> None:
        require_vector("bias", self.bias, 6, -MAX_FORCE, MAX_FORCE, form="[fx fy fz tx ty tz]")
        for i in range(3, 6):
            require_in(f"bias[{i}]", self.bias[i], -MAX_TORQUE, MAX_TORQUE, "N·m")
        if self.force_noise_std < 0 or self.torque_noise_std < 0:
            raise ValueError(
                "force_noise_std/torque_noise_std: expected >= 0, got "
                f"{self.force_noise_std}, {self.torque_noise_std}"
            )
        require_in("force_noise_std", self.force_noise_std, 0.0, 100.0, "N")
        require_in("torque_noise_std", self.torque_noise_std, 0.0, 10.0, "N·m")
        require_in("sample_period", self.sample_period, 0.0, 1.0, "s", open_low=True)
        require_seed("seed", self.seed)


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
        step = self.time_step
        require("time_step", step, 0 < step <= 0.01, "0 < time_step <= 0.01 s")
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
        radius = self.grasp_capture_radius
        require_in("grasp_capture_radius", radius, 0.0, 0.5, "m", open_low=True)


#: What an occluded bunch's leaves hide its peduncle from (``BunchConfig.hidden_from``).
HIDDEN_FROM = ("all", "head")


@dataclass
class BunchConfig:
    """One grape bunch: where its peduncle meets the cane (W, m), its mass [kg], and whether
    leaves hide the peduncle from the robot's side (``occluded``: from the head camera).
    ``hidden_from`` says from what, for an occluded bunch (:mod:`canopies_drake.station.vineyard`
    has the geometry): ``all``, leaves in front of and beside the peduncle hide it from every
    viewpoint the arm reaches, so the robot needs the operator; ``head``, one leaf hanging in
    front of it, its top edge level with the peduncle's top, hides it from the head camera's
    low line of sight but not from a wrist camera that looks over it."""

    name: str = "bunch"
    peduncle_top: list[float] = field(default_factory=lambda: [0.0, 0.8, 1.65])
    mass: float = 0.3
    occluded: bool = False
    hidden_from: str = "all"

    def validate(self) -> None:
        key = f"{self.name}.peduncle_top"
        require_vector(
            key, self.peduncle_top, 3, -MAX_DISTANCE, MAX_DISTANCE, "m", form="[x, y, z]"
        )
        require(f"{key}[2]", self.peduncle_top[2], self.peduncle_top[2] > 0, "a height > 0 in m")
        if self.hidden_from not in HIDDEN_FROM:
            raise ValueError(
                f"{self.name}.hidden_from: expected one of {', '.join(HIDDEN_FROM)}, "
                f"got {self.hidden_from!r}"
            )
        require_in(f"{self.name}.mass", self.mass, 0.05, 2.0, "kg")


@dataclass
class RandomBunches:
    """Seeded random bunches along the cane, added after the listed ones: ``count`` bunches
    with the peduncle top at a uniform x in ``x_range`` (W, m), ``depth_range`` [m] below the
    cane, a uniform mass in ``mass_range`` [kg], hidden behind a leaf with probability
    ``occluded_probability`` (and then, with probability ``head_only_probability``, from the
    head camera only: ``BunchConfig.hidden_from: head``, the wrist camera can find it), and at
    least ``min_spacing`` [m] (along x) from every other bunch. ``seed`` also jitters the
    canopy's leaves. The same seed gives the same row (the head-only draws come from a stream
    of their own, so a row's bunches do not depend on ``head_only_probability``)."""

    count: int = 0
    seed: int = 0
    x_range: list[float] = field(default_factory=lambda: [0.0, 0.6])
    depth_range: list[float] = field(default_factory=lambda: [0.08, 0.14])
    mass_range: list[float] = field(default_factory=lambda: [0.2, 0.45])
    occluded_probability: float = 0.0
    head_only_probability: float = 0.0
    min_spacing: float = 0.2

    def validate(self) -> None:
        require_integer("count", self.count, 0, MAX_BUNCHES, "bunches")
        require_seed("seed", self.seed)
        require_range("x_range", self.x_range, -MAX_DISTANCE, MAX_DISTANCE, "m")
        require_range("depth_range", self.depth_range, 0.0, MAX_DISTANCE, "m below the cane")
        if not self.depth_range[0] > 0:
            raise ValueError(
                f"depth_range: expected depths > 0 m below the cane, got {self.depth_range}"
            )
        require_range("mass_range", self.mass_range, 0.05, 2.0, "kg")
        for key in ("occluded_probability", "head_only_probability"):
            require(key, getattr(self, key), 0 <= getattr(self, key) <= 1, "0..1")
        require_in("min_spacing", self.min_spacing, 0.0, MAX_DISTANCE, "m")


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
        width = spec.x_range[1] - spec.x_range[0]
        # Draw whole rows until one is spaced as asked (none can be if they do not fit).
        for _ in range(1000 if (spec.count - 1) * spec.min_spacing <= width else 0):
            xs = rng.uniform(*spec.x_range, size=spec.count)
            every = np.sort(np.concatenate((listed, xs)))
            if len(every) < 2 or np.diff(every).min() >= spec.min_spacing:
                break
        else:
            raise ValueError(
                f"random_bunches: cannot place {spec.count} bunches {spec.min_spacing} m "
                f"apart in x_range {spec.x_range} beside the listed ones; widen x_range, "
                "lower min_spacing or count"
            )
        head_only = np.random.default_rng([spec.seed, 1]).uniform(size=spec.count)
        for i, x in enumerate(sorted(float(x) for x in xs)):
            depth = float(rng.uniform(*spec.depth_range))
            bunches.append(
                BunchConfig(
                    name=f"random_{i}",
                    peduncle_top=[x, self.cane_y, self.cane_height - depth],
                    mass=round(float(rng.uniform(*spec.mass_range)), 3),
                    occluded=bool(rng.uniform() < spec.occluded_probability),
                    hidden_from="head" if head_only[i] < spec.head_only_probability else "all",
                )
            )
        return bunches

    def validate(self) -> None:
        far = (-MAX_DISTANCE, MAX_DISTANCE, "m")
        if not 2 <= len(self.post_xs) <= 100:
            raise ValueError(f"post_xs: expected 2..100 posts [x, x, ...] in m, got {self.post_xs}")
        for i, x in enumerate(self.post_xs):
            require_in(f"post_xs[{i}]", x, *far)
        x0, x1 = min(self.post_xs), max(self.post_xs)
        if not x0 < x1:
            raise ValueError(f"post_xs: expected posts at two x or more, got {self.post_xs}")
        for key in ("post_y", "cane_y"):
            require_in(key, getattr(self, key), *far)
        require_in("post_height", self.post_height, 0.0, 10.0, "m", open_low=True)
        top = f"a height in (0, post_height = {self.post_height}] m"
        require("cane_height", self.cane_height, 0 < self.cane_height <= self.post_height, top)
        for i, b in enumerate(self.bunches):
            x, _, z = b.peduncle_top
            between = f"x within the posts (post_xs) [{x0}, {x1}] m"
            require(f"bunches[{i}].peduncle_top[0]", x, x0 <= x <= x1, between)
            below = f"a height at or below the cane, cane_height = {self.cane_height} m"
            require(f"bunches[{i}].peduncle_top[2]", z, z <= self.cane_height, below)
        spec = self.random_bunches
        if spec.count and not x0 <= spec.x_range[0] <= spec.x_range[1] <= x1:
            raise ValueError(
                f"random_bunches.x_range: expected a range within the posts [{x0}, {x1}] m, "
                f"got {spec.x_range}"
            )
        if spec.count and not spec.depth_range[1] < self.cane_height:
            raise ValueError(
                "random_bunches.depth_range: expected depths less than cane_height = "
                f"{self.cane_height} m (bunches above the ground), got {spec.depth_range}"
            )
        if len(self.bunches) + spec.count > MAX_BUNCHES:
            raise ValueError(
                f"bunches: expected at most {MAX_BUNCHES} bunches, listed and random_bunches.count "
                f"together, got {len(self.bunches)} + {spec.count}"
            )
        names = [b.name for b in self.layout()]
        if len(set(names)) != len(names):
            raise ValueError(f"bunches: expected unique names, got {names}")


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
class FTFilterConfig:
    """Wrist F/T filter parameters (:mod:`canopies_drake.ft_filter`).

    ``cutoff_hz``: low-pass cutoff [Hz] (gain 1/√2 there). ``threshold_sigma``: k, the contact
    threshold in standard deviations of the contact-free calibration window, plus
    ``force_floor`` [N] / ``torque_floor`` [N·m]. ``hysteresis``: the release threshold as a
    fraction of the contact threshold. ``min_contact_time`` / ``min_release_time`` [s]: how long
    the condition must hold to enter / leave contact. ``added_mass_window`` [s]: how long the
    system averages to weigh a grasped payload of unknown mass. ``warmup_time`` [s]: no contact
    is reported this long after initialization, while the sensor and the low-pass settle (the
    simulated station starts unloaded and rings for about 0.2 s). ``zero_time`` [s]: over the
    last this-long of the warm-up the robot holds still and the filter zeroes the sensor, as a
    real robot does at start: the window's mean is the bias (whatever the payload model leaves)
    and its spread sets the thresholds (k σ + floor); 0 keeps the thresholds it was given.
    ``drift_time_constant`` [s]: out of contact, the bias follows the compensated reading that
    slowly (a sensor's drift, a payload model's pose-dependent error); 0 freezes it.
    """

    cutoff_hz: float = 20.0
    threshold_sigma: float = 4.5
    force_floor: float = 0.1
    torque_floor: float = 0.01
    hysteresis: float = 0.5
    min_contact_time: float = 0.01
    min_release_time: float = 0.05
    added_mass_window: float = 0.2
    warmup_time: float = 0.5
    zero_time: float = 0.35
    drift_time_constant: float = 20.0

    def validate(self) -> None:
        # The cutoff's upper bound, the Nyquist frequency, is the scenario's (station.time_step).
        require_in("cutoff_hz", self.cutoff_hz, 0.0, 1e4, "Hz", open_low=True)
        require_in("threshold_sigma", self.threshold_sigma, 0.0, 100.0, "(k σ)", open_low=True)
        require_in("force_floor", self.force_floor, 0.0, 100.0, "N")
        require_in("torque_floor", self.torque_floor, 0.0, 10.0, "N·m")
        for key in (
            "min_contact_time",
            "min_release_time",
            "warmup_time",
            "zero_time",
            "drift_time_constant",
        ):
            require_time(key, getattr(self, key))
        require("hysteresis", self.hysteresis, 0 < self.hysteresis <= 1, "0 < hysteresis <= 1")
        require(
            "zero_time",
            self.zero_time,
            self.zero_time <= self.warmup_time,
            f"a time within the warm-up (<= warmup_time = {self.warmup_time} s)",
        )
        require_time("added_mass_window", self.added_mass_window, positive=True)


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


@dataclass
class CameraConfig:
    """One RGB-D camera: image size [px], horizontal field of view [deg] and ranges [m]."""

    width: int = 640
    height: int = 480
    fov_x_deg: float = 69.0  # Intel RealSense D435 colour camera
    clipping_near: float = 0.01
    clipping_far: float = 10.0
    depth_min: float = 0.07
    depth_max: float = 5.0

    def validate(self) -> None:
        for key in ("width", "height"):
            require_integer(key, getattr(self, key), 8, MAX_PIXELS, "px")
        require("fov_x_deg", self.fov_x_deg, 1.0 < self.fov_x_deg < 170.0, "1..170 deg")
        ranges = (self.clipping_near, self.depth_min, self.depth_max, self.clipping_far)
        if not (
            all(math.isfinite(v) for v in ranges)
            and 0 < self.clipping_near <= self.depth_min < self.depth_max <= self.clipping_far
            and self.clipping_far <= 1000.0
        ):
            raise ValueError(
                "clipping_near, depth_min, depth_max, clipping_far: expected finite "
                "0 < clipping_near <= depth_min < depth_max <= clipping_far <= 1000 in m, got "
                f"{', '.join(str(v) for v in ranges)}"
            )

    @property
    def fov_y(self) -> float:
        """Vertical field of view [rad] of square pixels with the horizontal ``fov_x_deg``."""
        return 2 * math.atan(math.tan(math.radians(self.fov_x_deg) / 2) * self.height / self.width)


def _wrist_camera() -> CameraConfig:
    # A quarter of the pixels: the wrist camera looks from 0.2–0.5 m, where 424x240 suffices.
    return CameraConfig(width=424, height=240)


@dataclass
class PerceptionConfig:
    """The detector stand-in (:mod:`canopies_drake.systems.perception`): cameras, decision
    threshold, timing and error model.

    ``confidence_threshold``: a peduncle counts as found at this confidence or more (Fig. 14).
    ``visible_fraction_zero`` f_0 and ``visible_fraction_full`` f_1: the rendered detector's
    confidence is 0 for a peduncle of which a fraction f_0 or less is visible and rises
    linearly to 1 at f_1 and above
    (:func:`canopies_drake.systems.perception.confidence_of_fraction`).
    ``latency`` [s]: from taking a request to publishing its detections; ``period`` [s]: between
    checks for a new request. A bunch with fewer than ``min_bunch_pixels`` visible berry pixels
    is not detected. Noise acts on each reported 3-D point as an RGB-D sensor's error does: the
    point's image coordinates get Gaussian ``pixel_noise_std`` [px] and its depth
    ``depth_noise_std`` [m]; a visible bunch goes unreported with probability
    ``miss_probability``; every draw comes from ``seed`` and the request id. The scripted
    detector reports ``scripted_visible_confidence`` for a peduncle in view and
    ``scripted_occluded_confidence`` for one behind a leaf.
    """

    head: CameraConfig = field(default_factory=CameraConfig)
    left_wrist: CameraConfig = field(default_factory=_wrist_camera)
    right_wrist: CameraConfig = field(default_factory=_wrist_camera)
    renderer_name: str = "vtk"
    confidence_threshold: float = 0.9
    visible_fraction_zero: float = 0.3
    visible_fraction_full: float = 0.9
    latency: float = 0.2
    period: float = 0.05
    min_bunch_pixels: int = 30
    pixel_noise_std: float = 0.5
    depth_noise_std: float = 0.003
    miss_probability: float = 0.0
    seed: int = 0
    scripted_visible_confidence: float = 0.97
    scripted_occluded_confidence: float = 0.3

    def validate(self) -> None:
        for name in CAMERAS:
            try:
                getattr(self, name).validate()
            except ValueError as e:
                raise ValueError(f"{name}.{e}") from None
        require(
            "confidence_threshold",
            self.confidence_threshold,
            0.0 < self.confidence_threshold <= 1.0,
            "a confidence in (0, 1]",
        )
        require(
            "visible_fraction_zero",
            self.visible_fraction_zero,
            0.0 <= self.visible_fraction_zero < 1.0,
            "a fraction 0 <= f_0 < 1",
        )
        require(
            "visible_fraction_full",
            self.visible_fraction_full,
            self.visible_fraction_zero < self.visible_fraction_full <= 1.0,
            f"a fraction f_0 = {self.visible_fraction_zero} < f_1 <= 1",
        )
        require_time("latency", self.latency)
        require_time("period", self.period, positive=True)
        # A bunch of more pixels than the smallest image has could never be detected.
        pixels = min(getattr(self, name).width * getattr(self, name).height for name in CAMERAS)
        require_integer("min_bunch_pixels", self.min_bunch_pixels, 1, pixels, "px (the images')")
        require_in("pixel_noise_std", self.pixel_noise_std, 0.0, 100.0, "px (a standard deviation)")
        require_in("depth_noise_std", self.depth_noise_std, 0.0, 1.0, "m (a standard deviation)")
        for key in (
            "miss_probability",
            "scripted_visible_confidence",
            "scripted_occluded_confidence",
        ):
            value = getattr(self, key)
            require(key, value, 0.0 <= value <= 1.0, "0..1")
        require_seed("seed", self.seed)

    def camera(self, name: str) -> CameraConfig:
        check_camera(name)
        return getattr(self, name)


def check_camera(name: str) -> None:
    """Raises ValueError unless ``name`` is one of :data:`CAMERAS`."""
    if name not in CAMERAS:
        raise ValueError(f"camera: expected one of {CAMERAS}, got {name!r}")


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
    #: The simulated operator who guides a tool when the harvest FSM asks for help (the lab's
    #: is ``lab.operator``).
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    #: "rendered" (RgbdSensor label and depth images) or "scripted" (ground truth + flags).
    perception: str = "rendered"
    #: The detector either way: cameras and error model (rendered), confidences (scripted),
    #: threshold and timing (both).
    perception_model: PerceptionConfig = field(default_factory=PerceptionConfig)
    #: The wrist F/T filters of both arms; they sample every ``station.time_step``.
    ft_filter: FTFilterConfig = field(default_factory=FTFilterConfig)
    lab: LabConfig = field(default_factory=LabConfig)

    def validate(self) -> None:
        step = self.station.time_step
        require(
            "duration",
            self.duration,
            step <= self.duration <= MAX_TIME,
            f"a positive time in s, from station.time_step = {step} to {MAX_TIME:g}",
        )
        pose = self.initial_base_pose
        far = (-MAX_DISTANCE, MAX_DISTANCE)
        require_vector("initial_base_pose", pose, 3, *far, form="[x, y, yaw] in m, m, rad")
        require_in("initial_base_pose[2]", pose[2], -math.pi, math.pi, "rad (the yaw)")
        fps = self.recording_fps
        require(
            "recording_fps",
            fps,
            0 < fps <= 1 / step,
            f"a frame rate in (0, 1 / station.time_step = {1 / step:g}] Hz",
        )
        check_hierarchy(self.hierarchy)
        if self.experiment not in ("hold", "harvest", "lab"):
            raise ValueError(f"experiment: expected hold, harvest or lab, got {self.experiment!r}")
        if self.perception not in ("rendered", "scripted"):
            raise ValueError(f"perception: expected rendered or scripted, got {self.perception!r}")
        if not 0 < self.velocity_scale <= 1:
            raise ValueError(f"velocity_scale: expected 0 < scale <= 1, got {self.velocity_scale}")
        nyquist = 0.5 / self.station.time_step
        if not self.ft_filter.cutoff_hz < nyquist:
            raise ValueError(
                f"ft_filter.cutoff_hz: expected below the filters' Nyquist frequency "
                f"0.5 / station.time_step = {nyquist:g} Hz, got {self.ft_filter.cutoff_hz}"
            )


def check_hierarchy(name: str) -> None:
    """Raises ValueError unless ``name`` is a file of ``configs/hierarchies/`` (without .yaml)
    or a path to a .yaml file, as :func:`canopies_drake.hqp.hierarchy.load_hierarchy_config`
    takes it."""
    known = sorted(p.stem for p in (CONFIGS_DIR / "hierarchies").glob("*.yaml"))
    if name in known or (name.endswith(".yaml") and Path(name).is_file()):
        return
    raise ValueError(
        f"hierarchy: expected one of {', '.join(known)} (configs/hierarchies/) or the path of "
        f"a .yaml file, got {name!r}"
    )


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
