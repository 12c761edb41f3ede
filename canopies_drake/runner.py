"""Runs a scenario end to end and writes its run folder.

A run folder holds ``scenario.yaml`` (the resolved scenario, loadable again), ``robot.yaml`` and
``controller.yaml`` as used, ``timeseries.npz`` (one ``numpy.load`` call; ``t`` plus one array
per logged signal, with ``*_names`` arrays naming the columns where they have names),
``events.jsonl`` (the FSM's events, one JSON object a line), ``summary.json`` (the verdict and
the run's figures) and ``recording.html`` (a self-contained Meshcat replay). It appears only
once complete (:class:`canopies_drake.run_folder.RunFolder`).

Experiments (``scenario.experiment``): ``hold`` — the station alone at its home pose, zero
commands; ``harvest`` — the whole architecture (:func:`canopies_drake.diagram.
build_harvest_diagram`), run until the FSM is done or ``duration`` runs out; ``lab`` — Section
6.1's validations (:func:`canopies_drake.diagram.build_lab_diagram`).

A run stopped by Ctrl-C or by an exception once the simulation has started still writes its
folder, with everything logged up to then: ``summary.json`` then holds ``interrupted`` (the
cause and the simulated time) and a failing verdict, and :func:`run` raises
:class:`RunInterrupted` naming the folder. A failure before the simulation starts (a bad
scenario, a diagram that does not build) leaves no folder.
"""

from __future__ import annotations

import contextlib
import gc
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from canopies_drake.config import CONFIGS_DIR, ConfigError, to_yaml
from canopies_drake.diagram import LOG_PERIOD, check_hardware_perception
from canopies_drake.joint_order import COMMANDED_VELOCITIES, HEAD_JOINTS, MEASURED_JOINTS, SIDES
from canopies_drake.run_folder import RunFolder
from canopies_drake.run_summary import fault_figures, run_figures
from canopies_drake.scenarios import Scenario, resolve
from canopies_drake.station.hardware import make_station
from canopies_drake.station.sim_station import Station

#: Column names of the logged signals that have them.
COLUMN_NAMES = {
    "joint_position_measured": list(MEASURED_JOINTS),
    "joint_velocity_measured": list(MEASURED_JOINTS),
    "joint_velocity_command": list(COMMANDED_VELOCITIES),
    "head_position_measured": list(HEAD_JOINTS),
    **{f"wrench_S_{s}": ["fx", "fy", "fz", "tx", "ty", "tz"] for s in SIDES},
    **{f"wrench_W_external_{s}": ["fx", "fy", "fz", "tx", "ty", "tz"] for s in SIDES},
    **{f"pose_measured_{s}": ["x", "y", "z", "qw", "qx", "qy", "qz"] for s in SIDES},
    **{f"pose_desired_{s}": ["x", "y", "z", "qw", "qx", "qy", "qz"] for s in SIDES},
    "solver_status": ["status", "cascade_s", "tick_s"],
    "fsm_phase": ["phase", "side"],
    "mode": list(SIDES),
}


#: Called after every simulated chunk with (simulated time [s], duration [s], wall time [s]).
Progress = Callable[[float, float, float], None]
#: Simulated time between progress reports and FSM checks [s].
CHUNK = 0.5


@dataclass
class Run:
    """What a simulation leaves behind for the run folder; ``interruption`` is the Ctrl-C or
    exception that stopped it early (``None`` when it ran to its end)."""

    arrays: dict[str, np.ndarray]
    events: list[dict]
    summary: dict
    interruption: BaseException | None = None


class RunInterrupted(Exception):
    """A run stopped early; its folder (``folder``) was written with what was logged, and
    ``summary.json`` says why (``reason``) and when (``at_s``). The cause is ``__cause__``."""

    def __init__(self, folder: Path, reason: str, at_s: float):
        super().__init__(f"run interrupted at t = {at_s:.2f} s ({reason}); run folder: {folder}")
        self.folder, self.reason, self.at_s = folder, reason, at_s


def _hold_diagram(scenario: Scenario, meshcat: Meshcat | None):
    robot, _ = resolve(scenario)
    builder = DiagramBuilder()
    station_diagram, station = make_station(scenario, robot)
    builder.AddNamedSystem("station", station_diagram)
    sources = {
        "joint_velocity_command": np.zeros(len(COMMANDED_VELOCITIES)),
        "head_position_command": np.zeros(2),
        **{f"tool_command_{s}": np.zeros(2) for s in SIDES},
        **{f"wrench_external_W_{s}": np.zeros(6) for s in SIDES},
    }
    for name, value in sources.items():
        source = builder.AddNamedSystem(f"{name}_source", ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station_diagram.GetInputPort(name))
    loggers = {
        name: LogVectorOutput(station_diagram.GetOutputPort(name), builder, LOG_PERIOD)
        for name in (
            "joint_position_measured",
            "joint_velocity_measured",
            *(f"wrench_S_{s}" for s in SIDES),
        )
    }
    visualizer = _visualizer(builder, station_diagram, scenario, meshcat)
    return Built(builder.Build(), station, loggers, visualizer)


@dataclass
class Built:
    """The diagram a run simulates, and the handles it reads: the station's, the loggers by
    name, the visualizer (None without Meshcat), the FSM (harvest runs) and the builder's
    whole result (harvest and lab runs)."""

    diagram: Diagram
    station: Station
    loggers: dict
    visualizer: MeshcatVisualizer | None
    fsm: object = None
    harvest: object = None


#: Seconds a run on hardware waits at start for the robot's first state message.
HARDWARE_WAIT_S = 5.0


def check_hardware(scenario: Scenario, shown: bool) -> None:
    """Raises ConfigError unless ``scenario`` can run on the robot: a harvest (the lab's pushes
    and the hold's check need the simulated plant) with ``scripted`` perception (the images
    are the robot's), and nothing ``shown`` in Meshcat (there is no simulated scene)."""
    if scenario.experiment != "harvest":
        raise ConfigError(
            "--hardware: only a harvest scenario runs on the robot, got experiment "
            f"{scenario.experiment!r}"
        )
    try:
        check_hardware_perception(scenario)
    except ValueError as e:
        raise ConfigError(f"--hardware: {e}") from None
    if shown:
        raise ConfigError("--meshcat: there is no simulated scene to show on hardware")


def build_diagram(
    scenario: Scenario, meshcat: Meshcat | None = None, *, hardware: bool = False
) -> Built:
    """The diagram :func:`simulate` runs for ``scenario``, by its experiment: the harvest
    (:func:`canopies_drake.diagram.build_harvest_diagram`), a lab validation
    (:func:`canopies_drake.diagram.build_lab_diagram`) or the station holding still (hold).
    ``canopies-drake diagram`` draws this one. With ``hardware`` the harvest's station is the
    LCM interface to the robot on the scenario's bus ``lcm_buses.default`` (only a harvest
    runs on hardware: the lab's pushes and the hold's check need the simulated plant)."""
    if hardware:
        check_hardware(scenario, meshcat is not None)
    if scenario.experiment == "harvest":
        from canopies_drake.diagram import build_harvest_diagram

        options = {"wait_for_state_timeout": HARDWARE_WAIT_S} if hardware else {}
        h = build_harvest_diagram(scenario, meshcat, hardware=hardware, **options)
        return Built(h.diagram, h.station, h.loggers, h.visualizer, h.systems["harvest_fsm"], h)
    if scenario.experiment == "lab":
        from canopies_drake.diagram import build_lab_diagram

        h = build_lab_diagram(scenario, meshcat)
        return Built(h.diagram, h.station, h.loggers, h.visualizer, None, h)
    return _hold_diagram(scenario, meshcat)


@contextlib.contextmanager
def frozen_heap():
    """Moves every object alive now (the diagram, the libraries) out of the garbage collector's
    reach while the block runs, so that its full collections do not walk them again and again
    (they were ~2% of a harvest run); the objects made meanwhile are collected as usual."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _visualizer(builder, station_diagram: Diagram, scenario: Scenario, meshcat):
    if meshcat is None:
        return None
    return MeshcatVisualizer.AddToBuilder(
        builder,
        station_diagram.GetOutputPort("query_object"),
        meshcat,
        MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / scenario.recording_fps),
    )


def _arrays(loggers: dict[str, VectorLogSink], context) -> dict[str, np.ndarray]:
    arrays = {}
    for key, logger in loggers.items():
        log = logger.FindLog(context)
        arrays["t"] = log.sample_times()
        arrays[key] = log.data().T
        if key in COLUMN_NAMES:
            arrays[f"{key}_names"] = np.array(COLUMN_NAMES[key])
    return arrays


def simulate(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    progress: Progress | None = None,
    live: bool = False,
    hardware: bool = False,
) -> Run:
    """Simulates ``scenario``; returns its time series, events and summary.

    With ``hardware`` the controller side runs against the robot over LCM
    (:func:`build_diagram`), paced at real time, with no scene to record (``meshcat`` must be
    None); the summary then has what the controller sees (events, CBF values, faults) and
    ``bunches_in_box`` None: the robot does not see into its box.

    The simulator takes ``scenario.simulator`` (Drake's ``SimulatorConfig``). ``meshcat`` records
    the run (and shows it as it goes with ``live``, which also paces the simulation at real time,
    whatever ``simulator.target_realtime_rate`` says). A Ctrl-C or exception during the
    simulation ends it early and is returned in :attr:`Run.interruption`, with the summary of
    what was logged."""
    robot, _ = resolve(scenario)
    built = build_diagram(scenario, meshcat, hardware=hardware)
    diagram, station, loggers, visualizer = (
        built.diagram,
        built.station,
        built.loggers,
        built.visualizer,
    )
    h, fsm = built.harvest, built.fsm
    simulator = Simulator(diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if live or hardware:
        simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()
    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=live)
    start = time.perf_counter()
    done_phase = None
    if fsm is not None:
        from canopies_drake.systems.harvest_fsm import Phase

        done_phase = Phase.DONE
        fsm_context = fsm.GetMyContextFromRoot(context)
    interruption = None
    try:
        with frozen_heap():
            simulator.Initialize()
            if hardware:  # the wait for the robot's first state is not run time to catch up
                simulator.ResetStatistics()
            while context.get_time() < scenario.duration - 1e-9:
                simulator.AdvanceTo(min(scenario.duration, context.get_time() + CHUNK))
                if progress is not None:
                    progress(context.get_time(), scenario.duration, time.perf_counter() - start)
                if (
                    done_phase is not None
                    and int(fsm.GetOutputPort("fsm_phase").Eval(fsm_context)[0]) == done_phase
                ):
                    break
    except (KeyboardInterrupt, Exception) as e:  # the folder still gets what was logged
        interruption = e
    wall = time.perf_counter() - start
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    arrays = _arrays(loggers, context)
    events = []
    if fsm is not None:
        events = [e.as_dict() for e in fsm.GetOutputPort("events").Eval(fsm_context)]
    controller_events = []
    if h is not None:
        ctrl = h.systems["hqp_controller"]
        controller_events = [
            e.as_dict()
            for e in ctrl.GetOutputPort("events").Eval(ctrl.GetMyContextFromRoot(context))
        ]
    t_end = float(context.get_time())
    summary = {
        "experiment": scenario.experiment,
        "simulated_time_s": t_end,
        "wall_time_s": wall,
        "real_time_factor": t_end / wall if wall > 0 else None,
        "hardware": hardware,
        "interrupted": None,
    }
    try:
        summary.update(run_figures(scenario, robot, station, context, arrays, events, h))
    except Exception:
        if interruption is None:
            raise
        # Too little was logged for the experiment's figures (e.g. stopped at t = 0).
    if h is not None:
        summary.update(fault_figures(controller_events, t_end))
        if "verdict" in summary:  # a fault fails the run: it stopped the robot
            no_faults = not any(summary["fault_counts"].values())
            verdict = summary["verdict"]
            verdict["no_faults"] = no_faults
            verdict["pass"] = bool(verdict.get("pass")) and no_faults
    # One timeline: the FSM's and the controller's events (faults, stops) by time.
    events = sorted(events + controller_events, key=lambda e: e["time"])
    if interruption is not None:
        reason = type(interruption).__name__
        if str(interruption):
            reason += f": {interruption}"
        summary["interrupted"] = {"reason": reason, "at_s": t_end}
        summary["verdict"] = {**summary.get("verdict", {}), "interrupted": True, "pass": False}
    return Run(arrays, events, summary, interruption)


def run(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    name: str | None = None,
    record: bool = True,
    meshcat: Meshcat | None = None,
    progress: Progress | None = None,
    live: bool = False,
    hardware: bool = False,
) -> Path:
    """Runs ``scenario`` and writes its run folder under ``out_dir``; returns the folder.
    With ``hardware`` it runs against the robot over LCM (:func:`simulate`), with no recording.

    The run folder is created before the simulation starts, so a bad ``out_dir`` fails at once
    and nothing half-written is left behind if the run fails before the simulation. A run that
    the simulation's Ctrl-C or exception stops writes its folder and raises
    :class:`RunInterrupted` (module docstring). ``live`` shows the run in ``meshcat`` as it
    goes, at real time; ``progress`` is called after every simulated chunk.
    """
    resolve(scenario)  # a bad robot or controller file fails before any folder exists
    if hardware:
        check_hardware(scenario, live)
    with RunFolder.create(out_dir, name) as folder:
        record = record and not hardware  # no simulated scene to record
        if (record or live) and meshcat is None:
            meshcat = Meshcat()
        result = simulate(
            scenario,
            meshcat if record or live else None,
            progress=progress,
            live=live,
            hardware=hardware,
        )
        folder.write_npz("timeseries.npz", **result.arrays)
        for event in result.events:
            folder.append_jsonl("events.jsonl", event)
        if not result.events:
            folder.write_text("events.jsonl", "")
        folder.write_text("scenario.yaml", to_yaml(scenario))
        folder.write_text("robot.yaml", (CONFIGS_DIR / scenario.robot_config).read_text())
        folder.write_text("controller.yaml", (CONFIGS_DIR / scenario.controller_config).read_text())
        folder.write_json("summary.json", result.summary)
        if record:
            folder.write_text("recording.html", meshcat.StaticHtml())
    if result.interruption is not None:
        info = result.summary["interrupted"]
        raise RunInterrupted(folder.final_path, info["reason"], info["at_s"]) from (
            result.interruption
        )
    return folder.final_path
