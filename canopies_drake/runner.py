"""Runs a scenario end to end and writes its run folder.

A run folder holds ``scenario.yaml`` (the resolved scenario, loadable again), ``robot.yaml`` and
``controller.yaml`` as used, ``timeseries.npz`` (one ``numpy.load`` call; ``t`` plus one array
per logged signal, with ``*_names`` arrays naming the columns), ``summary.json`` and
``recording.html`` (a self-contained Meshcat replay). It appears only once complete
(:class:`canopies_drake.run_folder.RunFolder`).

For now the robot holds its home pose (zero velocity command, tools open) in the vineyard; the
controller layers plug into :func:`build_diagram` as they arrive.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from canopies_drake.config import CONFIGS_DIR, to_yaml
from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS, SIDES
from canopies_drake.run_folder import RunFolder
from canopies_drake.scenarios import Scenario, resolve
from canopies_drake.station.sim_station import Station, home_positions, make_simulated_station

#: Station outputs logged into timeseries.npz, with the names of their columns.
LOGGED = {
    "joint_position_measured": list(MEASURED_JOINTS),
    "joint_velocity_measured": list(MEASURED_JOINTS),
    "joint_velocity_command": list(COMMANDED_VELOCITIES),
    **{f"wrench_S_{s}": ["fx", "fy", "fz", "tx", "ty", "tz"] for s in SIDES},
}
LOG_PERIOD = 0.01


@dataclass
class Built:
    diagram: Diagram
    station: Station
    loggers: dict[str, VectorLogSink]
    visualizer: MeshcatVisualizer | None


def build_diagram(scenario: Scenario, meshcat: Meshcat | None = None) -> Built:
    """The whole diagram for ``scenario``: station, command sources, loggers, visualizer."""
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
    loggers = {}
    for name in LOGGED:
        port = (
            station.diagram.GetOutputPort(name)
            if station.diagram.HasOutputPort(name)
            else builder.GetSubsystemByName(f"{name}_source").get_output_port()
        )
        loggers[name] = LogVectorOutput(port, builder, LOG_PERIOD)
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            station.diagram.GetOutputPort("query_object"),
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration, publish_period=1 / scenario.recording_fps
            ),
        )
    return Built(builder.Build(), station, loggers, visualizer)


def simulate(scenario: Scenario, meshcat: Meshcat | None = None) -> tuple[Built, Simulator, dict]:
    """Simulates ``scenario`` for its duration; returns the diagram, simulator and figures."""
    built = build_diagram(scenario, meshcat)
    simulator = Simulator(built.diagram)
    if built.visualizer is not None:
        built.visualizer.StartRecording(set_transforms_while_recording=False)
    simulator.Initialize()
    start = time.perf_counter()
    simulator.AdvanceTo(scenario.duration)
    wall = time.perf_counter() - start
    if built.visualizer is not None:
        built.visualizer.StopRecording()
        built.visualizer.PublishRecording()
    context = simulator.get_context()
    q = built.loggers["joint_position_measured"].FindLog(context).data()
    robot, _ = resolve(scenario)
    home = home_positions(robot, scenario.initial_base_pose)
    figures = {
        "simulated_time_s": scenario.duration,
        "wall_time_s": wall,
        "real_time_factor": scenario.duration / wall,
        "max_home_deviation": float(np.max(np.abs(q - home[:, None]))),
    }
    return built, simulator, figures


def run(
    scenario: Scenario,
    out_dir: str | Path,
    *,
    name: str | None = None,
    record: bool = True,
    meshcat: Meshcat | None = None,
) -> Path:
    """Runs ``scenario`` and writes its run folder under ``out_dir``; returns the folder.

    The run folder is created before the simulation starts, so a bad ``out_dir`` fails at once
    and nothing half-written is left behind if the run fails.
    """
    resolve(scenario)  # a bad robot or controller file fails before any folder exists
    with RunFolder.create(out_dir, name) as folder:
        if record and meshcat is None:
            meshcat = Meshcat()
        built, simulator, figures = simulate(scenario, meshcat if record else None)
        context = simulator.get_context()
        arrays = {}
        for key, logger in built.loggers.items():
            log = logger.FindLog(context)
            arrays["t"] = log.sample_times()
            arrays[key] = log.data().T
            arrays[f"{key}_names"] = np.array(LOGGED[key])
        folder.write_npz("timeseries.npz", **arrays)
        folder.write_text("scenario.yaml", to_yaml(scenario))
        folder.write_text("robot.yaml", (CONFIGS_DIR / scenario.robot_config).read_text())
        folder.write_text("controller.yaml", (CONFIGS_DIR / scenario.controller_config).read_text())
        folder.write_json("summary.json", figures)
        if record:
            folder.write_text("recording.html", meshcat.StaticHtml())
    return folder.final_path
