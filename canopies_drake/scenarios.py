"""Typed configuration: a scenario, one runnable experiment, and its loaders.

A scenario is a dataclass made of the typed configs of its parts (:mod:`.station_config`,
:mod:`.perception_config`, :mod:`.experiment_config`, :mod:`.controller_config`'s F/T filter);
it names its robot (:mod:`.robot_config`) and controller (:mod:`.controller_config`) files
relative to ``configs/``. Every YAML file under ``configs/`` maps onto one of these dataclasses
and is loaded with :func:`canopies_drake.config.load_typed` (unknown keys rejected, errors name
file and key); ``--set`` overrides (``station.time_step=0.001``) apply on top, as in Drake's
hardware_sim.
"""

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.lcm import DrakeLcmParams
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from canopies_drake.config import CONFIGS_DIR, ConfigError, load_typed
from canopies_drake.controller_config import (
    ControllerConfig,
    FTFilterConfig,
    load_controller_config,
)
from canopies_drake.experiment_config import HarvestConfig, LabConfig, OperatorConfig
from canopies_drake.perception_config import PerceptionConfig
from canopies_drake.robot_config import RobotConfig, load_robot_config
from canopies_drake.station_config import StationConfig, VineyardConfig
from canopies_drake.validation import MAX_DISTANCE, MAX_TIME, require, require_in, require_vector

#: The fastest control rate a scenario may ask for [Hz]: ten times the paper's 100 Hz.
MAX_CONTROL_RATE = 1000.0


@dataclass
class ControllerOptions:
    """What a scenario changes of its controller file. ``rate_hz`` [Hz]: the control rate, the
    same HQP ticking every 1 / rate_hz s (0: the file's ``period``, Table 2's 100 Hz); the
    plant must step at least as often (``station.time_step <= 1 / rate_hz``), e.g.
    ``--set controller.rate_hz=1000 --set station.time_step=0.001``."""

    rate_hz: float = 0.0

    def validate(self) -> None:
        require_in(
            "rate_hz", self.rate_hz, 0.0, MAX_CONTROL_RATE, "Hz (0: the controller file's period)"
        )


@dataclass
class Scenario:
    """One runnable experiment (``configs/scenarios/NAME.yaml``)."""

    #: ``hold`` (the station at home, zero commands), ``harvest`` (the whole architecture) or
    #: ``lab`` (Section 6.1's validations: controller, filters and scripted pushes, no FSM).
    experiment: str = "hold"
    robot_config: str = "robot.yaml"
    controller_config: str = "controller.yaml"
    controller: ControllerOptions = field(default_factory=ControllerOptions)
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
    #: Drake's simulator settings, applied with ``ApplySimulatorConfig`` (:func:`check_simulator`
    #: says which values are taken). The plant is discrete and no diagram here has continuous
    #: state, so the integrator's settings change nothing while the events come every 10 ms,
    #: under ``max_step_size``; ``target_realtime_rate`` paces the run (0: as fast as it goes;
    #: ``--meshcat`` sets 1).
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)
    #: Drake's LCM buses by name, as in hardware_sim; the hardware twin (controller and bridge)
    #: talks on :data:`TWIN_BUS` (``lcm_url`` "": LCM's default, ``udpm://239.255.76.67:7667``;
    #: ``channel_suffix``: appended to every channel name, to keep robots apart;
    #: ``defer_initialization`` as DrakeLcm takes it).
    lcm_buses: dict[str, DrakeLcmParams] = field(
        default_factory=lambda: {TWIN_BUS: DrakeLcmParams()}
    )

    def validate(self) -> None:
        check_simulator(self.simulator)
        check_lcm_buses(self.lcm_buses)
        step = self.station.time_step
        rate = self.controller.rate_hz
        if rate > 0 and step > (1.0 / rate) * (1 + 1e-9):
            raise ValueError(
                f"station.time_step: expected <= 1 / controller.rate_hz = {1.0 / rate:g} s (the "
                f"plant steps at least as often as the controller ticks), got {step}"
            )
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


def check_simulator(config: SimulatorConfig) -> None:
    """Raises ValueError unless Drake's ``config`` is one a run takes: a known
    ``integration_scheme``, ``max_step_size`` in (0, MAX_TIME] s, ``accuracy`` in (0, 1],
    ``target_realtime_rate`` in [0, 1000] (0: unpaced), and ``start_time`` 0 (a run's times,
    ``duration`` and every scripted time, count from 0). Keys are prefixed ``simulator.``."""
    schemes = GetIntegrationSchemes()
    if config.integration_scheme not in schemes:
        raise ValueError(
            f"simulator.integration_scheme: expected one of {', '.join(schemes)}, "
            f"got {config.integration_scheme!r}"
        )
    require_in("simulator.max_step_size", config.max_step_size, 0.0, MAX_TIME, "s", open_low=True)
    require_in("simulator.accuracy", config.accuracy, 0.0, 1.0, open_low=True)
    rate = config.target_realtime_rate
    require_in("simulator.target_realtime_rate", rate, 0.0, 1000.0, "x real time (0: unpaced)")
    start = config.start_time
    require("simulator.start_time", start, start == 0.0, "0 s (a run's times count from 0)")


#: The bus of ``Scenario.lcm_buses`` that the hardware twin's two sides talk on.
TWIN_BUS = "default"

#: The LCM providers an ``lcm_url`` may name (LCM's own).
LCM_PROVIDERS = ("udpm", "memq", "file", "tcpq")


def check_lcm_buses(buses: dict[str, DrakeLcmParams]) -> None:
    """Raises ValueError unless ``buses`` holds :data:`TWIN_BUS` and each bus's ``lcm_url`` is
    "" (LCM's default) or ``<provider>://...`` of :data:`LCM_PROVIDERS`. Keys are prefixed
    ``lcm_buses.``."""
    if TWIN_BUS not in buses:
        raise ValueError(
            f"lcm_buses: expected a bus {TWIN_BUS!r} (the hardware twin's), got {list(buses)}"
        )
    for name, params in buses.items():
        url = params.lcm_url
        provider, sep, _ = url.partition("://")
        if url and not (sep and provider in LCM_PROVIDERS):
            raise ValueError(
                f"lcm_buses.{name}.lcm_url: expected '' (LCM's default) or an LCM URL "
                f"{', '.join(p + '://...' for p in LCM_PROVIDERS)}, got {url!r}"
            )


def twin_bus(scenario: Scenario) -> DrakeLcmParams:
    """The LCM bus of ``scenario``'s hardware twin (:data:`TWIN_BUS`)."""
    return scenario.lcm_buses[TWIN_BUS]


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
    """Loads the robot and controller files a scenario names (relative to ``configs/``), the
    controller at the scenario's ``controller.rate_hz`` when it sets one."""
    controller = load_controller_config(CONFIGS_DIR / scenario.controller_config)
    if scenario.controller.rate_hz > 0:
        controller = dataclasses.replace(controller, period=1.0 / scenario.controller.rate_hz)
    return load_robot_config(CONFIGS_DIR / scenario.robot_config), controller
