"""The simulated station's typed configuration: plant step, servos and wrist F/T sensors, and
the vineyard row with its listed and seeded random bunches."""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from canopies_drake.leaf_geometry import HEAD_VIEWPOINT, shaded_peduncles
from canopies_drake.validation import (
    MAX_BUNCHES,
    MAX_DISTANCE,
    MAX_FORCE,
    MAX_TORQUE,
    require,
    require_in,
    require_integer,
    require_range,
    require_seed,
    require_vector,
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
    of their own, so a row's bunches do not depend on ``head_only_probability``).

    A row is drawn again when, seen from the vineyard's ``viewpoint``, the leaves that hide
    an occluded bunch from all would hide part of another bunch's peduncle
    (:func:`canopies_drake.leaf_geometry.shaded_peduncles`, with its margin): they hide a
    neighbour up to ~0.2 m away on the far side from the robot, from the head camera and from
    the nearby wrist viewpoints. So a bunch's label says what hides it. Rows whose first draw
    is clear are those drawn before this rule; over the field campaign's first 2000 rows the
    rule lowers the share of occluded bunches from 30.1 % to 27.6 %, most in the middle of
    a row. The leaf of a bunch hidden from the head only may still hide a neighbour closer
    than ~0.16 m from the head (a wrist viewpoint finds it)."""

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
    ``bunches`` and the seeded ``random_bunches`` (:meth:`layout` gives them all).

    ``viewpoint`` (W, m) is where the head camera looks from: its optical centre with the
    robot parked at the origin, as the harvest scenarios park it (move it with the base). A
    leaf that hides a peduncle from the head only hangs on the line of sight from there
    (:func:`canopies_drake.leaf_geometry.leaf_boxes`), and the row generator keeps leaves
    off neighbours as seen from there."""

    post_xs: list[float] = field(default_factory=lambda: [-1.5, 1.5])
    post_y: float = 1.1
    post_height: float = 2.1
    cane_y: float = 0.8
    cane_height: float = 1.8
    bunches: list[BunchConfig] = field(default_factory=list)
    random_bunches: RandomBunches = field(default_factory=RandomBunches)
    viewpoint: list[float] = field(default_factory=lambda: list(HEAD_VIEWPOINT))

    def layout(self) -> list[BunchConfig]:
        """Every bunch of the row: the listed ones, then ``random_bunches`` (named
        ``random_0``, ``random_1``, ...), drawn from its seed, so the same config gives the
        same row. Raises ValueError when they cannot be spaced as asked, with no leaf hiding
        another bunch's peduncle from ``viewpoint``."""
        spec = self.random_bunches
        bunches = list(self.bunches)
        if spec.count == 0:
            return bunches
        rng = np.random.default_rng(spec.seed)
        listed = [b.peduncle_top[0] for b in bunches]
        head_only = np.random.default_rng([spec.seed, 1]).uniform(size=spec.count)
        width = spec.x_range[1] - spec.x_range[0]
        # Draw whole rows until one is spaced as asked and no leaf of it hides another
        # bunch's peduncle (none can be if they do not fit).
        for _ in range(1000 if (spec.count - 1) * spec.min_spacing <= width else 0):
            xs = rng.uniform(*spec.x_range, size=spec.count)
            every = np.sort(np.concatenate((listed, xs)))
            if len(every) >= 2 and np.diff(every).min() < spec.min_spacing:
                continue
            row = self._random_row(rng, xs, head_only)
            if not self._shades_a_peduncle(bunches, row):
                return bunches + row
        raise ValueError(
            f"random_bunches: cannot place {spec.count} bunches {spec.min_spacing} m apart in "
            f"x_range {spec.x_range} beside the listed ones with no leaf hiding another "
            f"bunch's peduncle from viewpoint {self.viewpoint}; widen x_range, lower "
            "min_spacing, count or occluded_probability"
        )

    def _shades_a_peduncle(self, listed, row) -> bool:
        """Whether, seen from the viewpoint, the leaves that would hide an occluded bunch from
        all hide part of another bunch's peduncle, one of the two random. (Whether a leaf
        hides from the head only does not matter, so ``head_only_probability`` moves no
        bunch.)"""
        every = listed + row
        hiders = [dataclasses.replace(b, hidden_from="all") for b in every if b.occluded]
        random = {b.name for b in row}
        pairs = shaded_peduncles(every, hiders, self.viewpoint)
        return any(name in random or hider in random for name, hider in pairs)

    def _random_row(self, rng, xs, head_only) -> list[BunchConfig]:
        """The random bunches at ``xs``, named along x, with depths, masses and leaves drawn
        from ``rng`` (and the head-only draws ``head_only``)."""
        spec = self.random_bunches
        row = []
        for i, x in enumerate(sorted(float(x) for x in xs)):
            depth = float(rng.uniform(*spec.depth_range))
            row.append(
                BunchConfig(
                    name=f"random_{i}",
                    peduncle_top=[x, self.cane_y, self.cane_height - depth],
                    mass=round(float(rng.uniform(*spec.mass_range)), 3),
                    occluded=bool(rng.uniform() < spec.occluded_probability),
                    hidden_from="head" if head_only[i] < spec.head_only_probability else "all",
                )
            )
        return row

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
        require_vector("viewpoint", self.viewpoint, 3, *far, form="[x, y, z]")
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
