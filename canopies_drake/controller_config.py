"""The controller side's typed configuration: the HQP controller (``configs/controller.yaml``,
Table 2 of the paper), its fault monitor, and the wrist F/T filters."""

import math
from dataclasses import dataclass, field
from pathlib import Path

from canopies_drake.config import CONFIGS_DIR, load_typed
from canopies_drake.validation import (
    MAX_FORCE,
    require,
    require_in,
    require_integer,
    require_time,
    require_vector,
)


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


def load_controller_config(
    filename: str | Path = CONFIGS_DIR / "controller.yaml",
) -> ControllerConfig:
    return load_typed(ControllerConfig, filename)
