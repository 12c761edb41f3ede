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
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from canopies_drake.bunch_geometry import bunch_mass_properties
from canopies_drake.config import CONFIGS_DIR, ConfigError, to_yaml
from canopies_drake.joint_order import COMMANDED_VELOCITIES, HEAD_JOINTS, MEASURED_JOINTS, SIDES
from canopies_drake.robot_model import home_positions
from canopies_drake.run_folder import RunFolder
from canopies_drake.scenarios import Scenario, resolve
from canopies_drake.station.sim_station import Station, make_simulated_station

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
LOG_PERIOD = 0.01
#: How far below its threshold a CBF value may dip and still pass [m]: the issue's 1 mm, the
#: sampled-data CBF's second-order error over one tick (summary.json prints it).
CBF_TOLERANCE = 1e-3
#: How far past a position limit a joint may go and still pass [rad or m].
LIMIT_TOLERANCE = 1e-3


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
    station = make_simulated_station(scenario, robot)
    builder.AddNamedSystem("station", station.diagram)
    sources = {
        "joint_velocity_command": np.zeros(len(COMMANDED_VELOCITIES)),
        "head_position_command": np.zeros(2),
        **{f"tool_command_{s}": np.zeros(2) for s in SIDES},
        **{f"wrench_external_W_{s}": np.zeros(6) for s in SIDES},
    }
    for name, value in sources.items():
        source = builder.AddNamedSystem(f"{name}_source", ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), station.diagram.GetInputPort(name))
    loggers = {
        name: LogVectorOutput(station.diagram.GetOutputPort(name), builder, LOG_PERIOD)
        for name in (
            "joint_position_measured",
            "joint_velocity_measured",
            *(f"wrench_S_{s}" for s in SIDES),
        )
    }
    visualizer = _visualizer(builder, station.diagram, scenario, meshcat)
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
    if scenario.perception != "scripted":
        raise ConfigError(
            "--hardware: perception: on the robot the images are its own; expected 'scripted' "
            f"(--set perception=scripted), got {scenario.perception!r}"
        )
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
        summary.update(_figures(scenario, robot, station, context, arrays, events, h))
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


def fault_figures(controller_events: list[dict], t_end: float) -> dict:
    """The controller's faults and protective stops: onsets per fault kind, the number of
    stops and the total time stopped [s] up to ``t_end``, and whether a stop still holds."""
    from canopies_drake.hqp.faults import FAULT_KINDS

    counts = dict.fromkeys(FAULT_KINDS, 0)
    stops, stopped_s, since = 0, 0.0, None
    for e in controller_events:
        if e["kind"] == "fault":
            counts[e["fault"]] += 1
        elif e["kind"] == "protective_stop":
            stops, since = stops + 1, e["time"]
        elif e["kind"] == "resume" and since is not None:
            stopped_s, since = stopped_s + e["time"] - since, None
    if since is not None:
        stopped_s += t_end - since
    return {
        "fault_counts": counts,
        "protective_stops": stops,
        "protective_stop_s": stopped_s,
        "stopped_at_end": since is not None,
    }


def _figures(scenario, robot, station, context, arrays, events, h) -> dict:
    if scenario.experiment == "harvest":
        return _harvest_summary(scenario, robot, station, context, arrays, events, h)
    if scenario.experiment == "lab":
        return _lab_summary(scenario, robot, context, arrays, h)
    home = home_positions(robot, scenario.initial_base_pose)
    deviation = float(np.max(np.abs(arrays["joint_position_measured"] - home[None, :])))
    return {"max_home_deviation": deviation, "verdict": {"pass": deviation < 0.01}}


def bunch_in_box(station: Station, context, index: int) -> bool:
    """Whether bunch ``index`` lies in the collecting box: its centre of mass inside the box's
    0.40 x 0.50 m floor and below its 0.35 m rim height (box frame). The centre of mass, not
    the peduncle frame: a bunch that tips over in the box lies with its stem (which has no
    collision geometry) through the floor, its peduncle frame 6 cm under it."""
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    handle = station.bunches[index]
    bunch = plant.GetBodyByName("peduncle", handle.model_instance)
    com_P, _ = bunch_mass_properties(handle.config)
    box = plant.GetFrameByName("collecting_box").CalcPoseInWorld(pc)
    p = box.inverse() @ (bunch.EvalPoseInWorld(pc) @ com_P)
    return bool(abs(p[0]) < 0.2 and abs(p[1]) < 0.25 and 0.0 < p[2] < 0.35)


#: A command "reverses" when its rate changes sign between two extrema this far apart, as a
#: fraction of its velocity limit.
CHATTER_SWING = 0.2


def motion_figures(robot, arrays) -> dict:
    """How the robot moved: the largest measured joint speed over its velocity limit (torso
    and arms, Table 1's hardware limits) and whose it is, and command chatter: per commanded
    velocity, the reversals (extrema of the command at least ``CHATTER_SWING`` of its limit
    from the previous one) per second; the largest of them and whose it is."""
    from canopies_drake.hqp.hierarchy import command_limits

    _, _, v_lo, v_hi = command_limits(robot)
    limit = np.maximum(-v_lo, v_hi)
    measured = np.abs(arrays["joint_velocity_measured"][:, 3:]) / limit[2:]
    command = arrays["joint_velocity_command"] / limit
    seconds = max(float(arrays["t"][-1] - arrays["t"][0]), 1e-9) if len(arrays["t"]) else 1e-9
    reversals = [_reversals(command[:, j]) / seconds for j in range(command.shape[1])]
    worst = int(np.argmax(reversals))
    fastest = int(np.argmax(measured.max(axis=0))) if measured.size else None
    return {
        "largest_velocity_ratio": float(measured.max()) if measured.size else 0.0,
        "largest_velocity_joint": None if fastest is None else MEASURED_JOINTS[3 + fastest],
        "chatter_reversals_per_s": float(reversals[worst]),
        "chatter_command": COMMANDED_VELOCITIES[worst],
    }


def _reversals(x: np.ndarray) -> int:
    """How often the normalized command ``x`` turns back by at least ``CHATTER_SWING``."""
    count, anchor, direction = 0, x[0] if len(x) else 0.0, 0.0
    for value in x[1:]:
        step = value - anchor
        if direction == 0.0:
            if abs(step) >= CHATTER_SWING:
                direction, anchor = math.copysign(1.0, step), value
        elif step * direction > 0:
            anchor = value  # still going the same way: a new extremum
        elif abs(step) >= CHATTER_SWING:
            count, direction, anchor = count + 1, -direction, value
    return count


def _safety_figures(robot, context, arrays, h) -> dict:
    """Minimum CBF value per safety task (m or rad above its threshold), the largest joint
    limit excess (rad or m) and the solver's record."""
    ctrl = h.systems["hqp_controller"]
    names = ctrl.cbf_names
    thresholds = ctrl.GetOutputPort("cbf_thresholds").Eval(ctrl.GetMyContextFromRoot(context))
    cbf = arrays["cbf_values"]  # inf before the first tick and for rows without a limit
    margins = {}
    for task in dict.fromkeys(n.split("[")[0] for n in names):
        values = cbf[:, [i for i, n in enumerate(names) if n.startswith(task + "[")]]
        values = values[np.isfinite(values)]
        margins[task] = float(values.min()) if values.size else None
    q = arrays["joint_position_measured"][:, 3:]
    lo = np.array([j.position[0] for j in robot.joints])
    hi = np.array([j.position[1] for j in robot.joints])
    excess = float(np.max(np.maximum(q - hi, lo - q).clip(min=0.0)))
    status = arrays["solver_status"]
    return {
        "min_cbf_margin_m": margins,
        "cbf_thresholds_m": {
            n: float(t) for n, t in zip(names, thresholds, strict=True) if n.endswith("[0]")
        },
        "largest_limit_excess": excess,
        "tolerances": {"cbf_m": CBF_TOLERANCE, "joint_limit": LIMIT_TOLERANCE},
        "safety_respected": bool(
            all(m is None or m > -CBF_TOLERANCE for m in margins.values())
            and excess < LIMIT_TOLERANCE
        ),
        "solver_status_counts": {
            str(int(k)): int(n)
            for k, n in zip(*np.unique(status[:, 0], return_counts=True), strict=True)
        },
        "tick_time_median_us": float(np.median(status[:, 2]) * 1e6),
        "tick_time_p99_us": float(np.percentile(status[:, 2], 99) * 1e6),
        **motion_figures(robot, arrays),
    }


def help_sequence_ok(kinds: list[str]) -> bool:
    """Whether every help request in the event ``kinds`` is followed by the end of its guided
    phase (``guided_end``, or ``guided_timeout`` when the bunch is given up) before any cut or
    release; a request asked again (another ``help_request``) waits for the same end, and
    bunches harvested autonomously before it do not count."""
    ends = ("guided_end", "guided_timeout", "cut", "release")
    order = [k for k in kinds if k == "help_request" or k in ends]
    requests = [i for i, k in enumerate(order) if k == "help_request"]

    def guided_to_its_end(i: int) -> bool:
        end = next((k for k in order[i + 1 :] if k in ends), None)
        return end in ("guided_end", "guided_timeout")

    return bool(requests) and all(guided_to_its_end(i) for i in requests)


def harvest_verdict(in_box: list[bool] | None, events: list[dict], safety: bool) -> dict:
    """A harvest's verdict from which bunches lie in the box (None on hardware, where the
    controller does not see into it: then ``bunches_released`` counts the FSM's releases
    instead), the FSM's events and whether safety held. It passes when safety held, the FSM
    finished, every bunch is in the box (where that is known) and, after a help request, the
    help sequence was followed."""
    kinds = [e["kind"] for e in events]
    if in_box is None:
        verdict = {"bunches_in_box": None, "all_bunches_in_box": None}
        verdict["bunches_released"] = kinds.count("release")
    else:
        verdict = {
            "bunches_in_box": int(sum(in_box)),
            "all_bunches_in_box": bool(all(in_box)) if in_box else False,
        }
    verdict["safety_respected"] = safety
    verdict["finished"] = bool(events and events[-1]["phase"] == "done")
    if "help_request" in kinds:
        verdict["help_then_guided_then_autonomous"] = help_sequence_ok(kinds)
    counted = ("bunches_in_box", "bunches_released")
    verdict["pass"] = all(v for k, v in verdict.items() if k not in counted and v is not None)
    return verdict


def _harvest_summary(scenario, robot, station, context, arrays, events, h) -> dict:
    figures = _safety_figures(robot, context, arrays, h)
    if station is None:  # on hardware: the controller does not see into the box
        names = [b.name for b in scenario.vineyard.layout()]
        in_box = None
    else:
        names = [b.config.name for b in station.bunches]
        in_box = [bunch_in_box(station, context, i) for i in range(len(station.bunches))]
    verdict = harvest_verdict(in_box, events, figures.pop("safety_respected"))
    times = {}
    for e in events:
        times.setdefault(f"{e['kind']}:{e['phase']}", e["time"])
    guided = [e for e in events if e["kind"] == "guided_end"]
    return {
        "verdict": verdict,
        "bunches": dict(zip(names, in_box or [None] * len(names), strict=True)),
        **figures,
        "event_times_s": times,
        "no_contact_before_return_s": guided[0].get("no_contact_s") if guided else None,
    }


def _at(arrays, t: float) -> int:
    """Index of the first sample at or after ``t`` (the last one past the end)."""
    return min(int(np.searchsorted(arrays["t"], t)), len(arrays["t"]) - 1)


#: A constraint push "stops" the tool when, over its last :data:`STOP_WINDOW` s, the operator
#: still pulls with at least STOP_MIN_PULL [N], the tool's mean speed stays below
#: STOP_MAX_SPEED [m/s] and some CBF row is within STOP_MAX_MARGIN [m] of its threshold.
STOP_WINDOW, STOP_MIN_PULL, STOP_MAX_SPEED, STOP_MAX_MARGIN = 1.0, 10.0, 0.005, 0.005


def _push_window(arrays, push, free_space: bool) -> dict:
    """Figures of one scripted push: how far the tool moved along the initial push direction
    [m], and over the push's last :data:`STOP_WINDOW` s its mean speed (path length over time)
    and mean speed along the operator's pull [m/s], the mean pull [N] and the smallest CBF
    value above its threshold [m]."""
    side = push.side
    p = arrays[f"pose_measured_{side}"][:, :3]
    i0, i1 = _at(arrays, push.t_start), _at(arrays, push.t_end) - 1
    direction = (np.asarray(push.toward_W) - p[i0]) if push.toward_W else push.force_W
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    tail = slice(_at(arrays, push.t_end - STOP_WINDOW), i1 + 1)
    steps = np.diff(p[tail], axis=0)
    span = max(LOG_PERIOD * len(steps), LOG_PERIOD)
    force = arrays[f"operator_wrench_{side}"][tail, :3]
    pull = np.linalg.norm(force, axis=1)
    f_hat = force[1:] / np.maximum(pull[1:, None], 1e-9)
    cbf = arrays["cbf_values"][tail]
    finite = np.isfinite(cbf)
    return {
        "moved_along_push_m": float((p[i1] - p[i0]) @ d),
        "final_speed_m_s": float(np.linalg.norm(steps, axis=1).sum() / span),
        "final_speed_along_pull_m_s": float(np.einsum("ij,ij->i", steps, f_hat).sum() / span),
        "final_pull_n": float(pull.mean()),
        "closest_cbf_m": float(cbf[finite].min()) if finite.any() else None,
        "free_space": free_space,
    }


def rest_times(pushes, duration: float) -> list[float]:
    """When the tool is at rest between pushes: just before the first push, then 70 % of the way
    from each moment every push has ended (pushes may overlap, e.g. a second push before the
    first ends, which makes the tool's path a loop) to the next push, or the run's end."""
    if not pushes:
        return []
    windows = sorted((p.t_start, p.t_end) for p in pushes)
    rests, end = [windows[0][0] - 0.1], windows[0][1]
    for start, stop in windows[1:] + [(duration, duration)]:
        if start > end:  # every push has ended: a release
            rests.append(end + 0.7 * (min(start, duration) - end))
        end = max(end, stop)
    return rests


def _lab_summary(scenario, robot, context, arrays, h) -> dict:
    """Section 6.1's claims as figures and a verdict (see each kind's docstring in
    :class:`canopies_drake.experiment_config.LabConfig`)."""
    figures = _safety_figures(robot, context, arrays, h)
    verdict = {"safety_respected": figures.pop("safety_respected")}
    kind = scenario.lab.kind
    # Pushes the run did not reach (a shortened duration) say nothing.
    pushes = [p for p in scenario.lab.pushes if p.t_end <= scenario.duration]
    if kind == "hand_guiding":
        windows = [_push_window(arrays, push, free_space=k == 0) for k, push in enumerate(pushes)]
        figures["pushes"] = windows
        verdict["moves_with_the_push_in_free_space"] = bool(
            windows and windows[0]["moved_along_push_m"] > 0.1
        )
        verdict["stops_at_each_constraint"] = bool(
            len(windows) > 1
            and all(
                w["final_pull_n"] >= STOP_MIN_PULL
                and w["final_speed_m_s"] < STOP_MAX_SPEED
                and w["closest_cbf_m"] is not None
                and w["closest_cbf_m"] < STOP_MAX_MARGIN
                for w in windows[1:]
            )
        )
    elif kind == "posture":
        side = pushes[0].side if pushes else "right"
        rests = rest_times(pushes, scenario.duration)
        q = arrays["joint_position_measured"][:, 3:]
        p = arrays[f"pose_measured_{side}"][:, :3]
        first = _at(arrays, rests[0]) if rests else 0
        drift = [float(np.max(np.abs(q[_at(arrays, t)] - q[first]))) for t in rests[1:]]
        back = [float(np.linalg.norm(p[_at(arrays, t)] - p[first])) for t in rests[1:]]
        figures.update(
            {"rest_times_s": rests, "internal_drift_rad": drift, "tool_return_error_m": back}
        )
        verdict["tool_returns_after_each_release"] = bool(back and max(back) < 0.005)
        if "posture" in scenario.hierarchy:
            verdict["same_internal_configuration"] = bool(drift and max(drift) < 0.02)
    verdict["pass"] = all(verdict.values())
    return {"verdict": verdict, **figures}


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
