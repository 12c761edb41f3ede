"""The robot's typed configuration (``configs/robot.yaml``): Table 1's joint and base limits,
the home pose and the safety tasks' points, walls and obstacles (Sections 5.1.2-5.1.3)."""

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from canopies_drake.config import CONFIGS_DIR, check_interval, load_typed
from canopies_drake.joint_order import ARM_JOINTS, MEASURED_JOINTS, TORSO_JOINTS
from canopies_drake.validation import MAX_DISTANCE, require, require_range, require_vector

INF = math.inf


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


def load_robot_config(filename: str | Path = CONFIGS_DIR / "robot.yaml") -> RobotConfig:
    return load_typed(RobotConfig, filename)
