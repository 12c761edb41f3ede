"""The whole architecture of Figure 2 as one Drake Diagram, built from a scenario.

:func:`build_harvest_diagram` reads top to bottom: the station (simulated, or any system with
the same ports, e.g. :func:`canopies_drake.station.hardware.make_hardware_interface`),
measured tool poses, perception, trajectory generation, the wrist F/T filters, the HQP
controller, the harvest FSM, the simulated operator, the speaker, and the loggers. Every layer
is its own named System, so ``diagram.GetGraphvizString()`` draws Figure 2.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput, VectorLogSink

from canopies_drake.bunch_geometry import P_PG
from canopies_drake.controller_config import FTFilterConfig
from canopies_drake.ft_filter import ContactThresholds, PayloadEstimate
from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS, SIDES
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import RobotConfig
from canopies_drake.robot_model import home_positions, robot_index_map, robot_model
from canopies_drake.scenarios import Scenario, resolve
from canopies_drake.spatial import rotation_to_quaternion
from canopies_drake.station.hardware import make_station
from canopies_drake.station.sim_station import Station
from canopies_drake.systems.end_effectors import EndEffectorPoses
from canopies_drake.systems.ft_filter import WristFTFilter
from canopies_drake.systems.harvest_fsm import HarvestFSM, Speaker
from canopies_drake.systems.hqp_controller import HQPControllerSystem
from canopies_drake.systems.human_operator import HumanOperator
from canopies_drake.systems.markers import RecordingMarkers
from canopies_drake.systems.perception import ScriptedPerception, add_perception, aim_head_camera
from canopies_drake.systems.trajectory_generator import TrajectoryGenerator

#: Sample period of every logged signal [s] (the run folder's time series, every figure's step).
LOG_PERIOD = 0.01


@dataclass
class HarvestDiagram:
    diagram: Diagram
    station: Station | None  # None on hardware
    systems: dict
    loggers: dict[str, VectorLogSink]
    visualizer: MeshcatVisualizer | None


class TruePeduncle(LeafSystem):
    """Ground truth for the simulated operator: the grasp point G (W) of the bunch the FSM is
    working on (the operator sees the real peduncle; the robot does not)."""

    def __init__(self, bunches):
        super().__init__()
        self._points = {b.name: np.add(b.peduncle_top, P_PG) for b in bunches}
        self._bunch = self.DeclareAbstractInputPort("bunch", AbstractValue.Make(""))
        self.DeclareVectorOutputPort("target_W", 3, self._calc)

    def _calc(self, context, out):
        out.SetFromVector(self._points.get(self._bunch.Eval(context), np.zeros(3)))


def nominal_payload(plant: MultibodyPlant, robot_instance, side: str) -> PayloadEstimate:
    """The tool's mass and centre of mass in the sensor frame S from the model (no bias): what
    identification finds on a bias-free sensor
    (:func:`canopies_drake.ft_calibration.identify_payload_in_simulation` fits it)."""
    context = plant.CreateDefaultContext()
    S = plant.GetBodyByName(f"{side}_tool_link", robot_instance)
    bodies = [S.index()] + [
        plant.GetBodyByName(f"{side}_{n}_link", robot_instance).index()
        for n in ("gripper_finger_a", "gripper_finger_b", "cutter")
    ]
    M = plant.CalcSpatialInertia(context, S.body_frame(), bodies)
    return PayloadEstimate(M.get_mass(), M.get_com(), np.zeros(3), np.zeros(3))


def noise_thresholds(scenario: Scenario, config: FTFilterConfig) -> ContactThresholds:
    """Contact thresholds from the sensor's configured white noise (k σ + floor per axis)."""
    ft = scenario.station.wrist_ft
    std = np.array([ft.force_noise_std] * 3 + [ft.torque_noise_std] * 3)
    floor = np.array([config.force_floor] * 3 + [config.torque_floor] * 3)
    return ContactThresholds(np.zeros(6), std, config.threshold_sigma * std + floor)


def torso_axis_in_base(plant: MultibodyPlant, robot_instance) -> np.ndarray:
    """A point on the torso's yaw axis in the base frame B [m] (the harvest FSM's approach
    origin), from the model: the origin of the ``torso_yaw`` joint's frame on the base."""
    joint = plant.GetJointByName("torso_yaw", robot_instance)
    base = plant.GetFrameByName("base_link", robot_instance)
    return joint.frame_on_parent().CalcPose(plant.CreateDefaultContext(), base).translation()


def _robot_positions(plant, instance, q_measured) -> np.ndarray:
    """The robot instance's q with the 19 measured joints set (head and tools at zero)."""
    q = plant.GetPositions(plant.CreateDefaultContext(), instance)
    q[robot_index_map(plant, instance, MEASURED_JOINTS)[0]] = q_measured
    return q


def _velocity_scale(scenario: Scenario, held) -> np.ndarray:
    """The per-command scale of the velocity limits: ``scenario.velocity_scale``, 0 for the
    ``held`` commands (their limits are zero: the controller never moves them)."""
    scale = np.full(len(COMMANDED_VELOCITIES), scenario.velocity_scale)
    scale[[COMMANDED_VELOCITIES.index(n) for n in held]] = 0.0
    return scale


def home_tcp_in_base(robot: RobotConfig) -> dict:
    """Each side's home TCP pose (p, quaternion wxyz) in the base frame B (base at origin)."""
    state = RobotKinematics(robot).compute(home_positions(robot))
    return {
        s: (state.frames[f"{s}_tcp"].p_W, rotation_to_quaternion(state.frames[f"{s}_tcp"].R_W))
        for s in SIDES
    }


def _add_ft_filters(builder, scenario: Scenario, robot: RobotConfig, S) -> dict:
    """Both wrist F/T filters on the station ``S``'s wrench and joint outputs, compensating the
    model's tools, thresholds from the configured noise until they zero, sampling once per
    plant step (the reaction wrench changes no more often); by side."""
    model = robot_model(robot)
    filters = {}
    for s in SIDES:
        f = filters[s] = builder.AddNamedSystem(
            f"ft_filter_{s}",
            WristFTFilter(
                robot,
                s,
                nominal_payload(model.plant, model.instance, s),
                noise_thresholds(scenario, scenario.ft_filter),
                scenario.ft_filter,
                period=scenario.station.time_step,
            ),
        )
        builder.Connect(S.GetOutputPort(f"wrench_S_{s}"), f.GetInputPort("wrench_S"))
        builder.Connect(
            S.GetOutputPort("joint_position_measured"), f.GetInputPort("joint_position_measured")
        )
    return filters


def _add_logging(builder, scenario, S, ctrl, ee, trajectory, filters, operator, extra, meshcat):
    """Loggers (every ``LOG_PERIOD``) of the signals a run folder keeps, plus ``extra``, and,
    when ``meshcat`` is given, a Meshcat visualizer of the station's scene and the
    :class:`~canopies_drake.systems.markers.RecordingMarkers` (targets, detections, forces) at
    the same rate."""
    logs = {
        "joint_position_measured": S.GetOutputPort("joint_position_measured"),
        "joint_velocity_measured": S.GetOutputPort("joint_velocity_measured"),
        "head_position_measured": S.GetOutputPort("head_position_measured"),
        "joint_velocity_command": ctrl.GetOutputPort("joint_velocity_command"),
        "cbf_values": ctrl.GetOutputPort("cbf_values"),
        "level_violations": ctrl.GetOutputPort("level_violations"),
        "solver_status": ctrl.GetOutputPort("solver_status"),
        **extra,
    }
    for s in SIDES:
        # The raw reading as the filter sampled it (the station's port, read after a step,
        # would already hold the next sample's noise).
        logs[f"wrench_S_{s}"] = filters[s].GetOutputPort("wrench_S_sampled")
        logs[f"wrench_W_external_{s}"] = filters[s].GetOutputPort("wrench_W_external")
        logs[f"contact_{s}"] = filters[s].GetOutputPort("contact")
        logs[f"pose_measured_{s}"] = ee.GetOutputPort(f"pose_measured_{s}")
        logs[f"pose_desired_{s}"] = trajectory.GetOutputPort(f"pose_desired_{s}")
        logs[f"operator_wrench_{s}"] = operator.GetOutputPort(f"wrench_external_W_{s}")
    loggers = {name: LogVectorOutput(port, builder, LOG_PERIOD) for name, port in logs.items()}
    for name, logger in loggers.items():
        logger.set_name(f"log_{name}")
    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder,
            S.GetOutputPort("query_object"),
            meshcat,
            MeshcatVisualizerParams(
                role=Role.kIllustration, publish_period=1 / scenario.recording_fps
            ),
        )
        markers = builder.AddNamedSystem(
            "recording_markers",
            RecordingMarkers(
                meshcat,
                1 / scenario.recording_fps,
                detection_slots=len(scenario.vineyard.layout()),
            ),
        )
        for s in SIDES:
            builder.Connect(
                trajectory.GetOutputPort(f"X_WE_desired_{s}"),
                markers.GetInputPort(f"X_WE_desired_{s}"),
            )
            builder.Connect(
                ee.GetOutputPort(f"X_WE_measured_{s}"), markers.GetInputPort(f"X_WE_measured_{s}")
            )
            builder.Connect(
                operator.GetOutputPort(f"wrench_external_W_{s}"),
                markers.GetInputPort(f"wrench_W_applied_{s}"),
            )
            builder.Connect(
                filters[s].GetOutputPort("wrench_W_external"),
                markers.GetInputPort(f"wrench_W_external_{s}"),
            )
        # Only the harvest diagram has perception; the lab's markers show no detections.
        if builder.HasSubsystemNamed("perception"):
            builder.Connect(
                builder.GetSubsystemByName("perception").GetOutputPort("detections"),
                markers.GetInputPort("detections"),
            )
    return loggers, visualizer


def check_hardware_perception(scenario: Scenario) -> None:
    """Raises ValueError unless ``scenario``'s perception can run on the robot: ``scripted``
    (the images are the robot's own; the partners' detector would replace it)."""
    if scenario.perception != "scripted":
        raise ValueError(
            "perception: on the robot the images are its own; expected 'scripted' "
            f"(--set perception=scripted), got {scenario.perception!r}"
        )


def build_harvest_diagram(
    scenario: Scenario,
    meshcat: Meshcat | None = None,
    *,
    hardware: bool = False,
    lcm=None,
    **interface_options,
) -> HarvestDiagram:
    """The full diagram for ``scenario``: with the simulated station, or with ``hardware``
    the LCM interface to the robot (same ports) on ``lcm`` (a ``DrakeLcmParams``, ``LcmBuses``
    or DrakeLcmInterface; by default the scenario's ``lcm_buses.default``), ``interface_options``
    going to :func:`canopies_drake.station.hardware.make_hardware_interface`. On hardware the
    cameras are the robot's, so perception must be ``scripted`` (the partners' detector would
    replace it) and there is no Meshcat scene to draw."""
    robot, controller = resolve(scenario)
    bunches = scenario.vineyard.layout()  # the listed and the seeded random ones
    builder = DiagramBuilder()
    model = robot_model(robot)  # the robot alone: payload, head aim
    robot_plant, robot_instance = model.plant, model.instance
    if hardware:
        check_hardware_perception(scenario)
        interface_options.setdefault("publish_period", controller.period)
    station_diagram, station = make_station(
        scenario, robot, hardware=hardware, lcm=lcm, **interface_options
    )
    S = builder.AddNamedSystem("station", station_diagram)
    home = home_positions(robot, scenario.initial_base_pose)
    q = S.GetOutputPort("joint_position_measured")

    ee = builder.AddNamedSystem("end_effector_poses", EndEffectorPoses(robot))
    builder.Connect(q, ee.GetInputPort("joint_position_measured"))

    if scenario.perception == "rendered":
        perception, _ = add_perception(builder, station, scenario.perception_model)
    else:
        perception = builder.AddNamedSystem(
            "perception", ScriptedPerception.from_bunches(bunches, scenario.perception_model)
        )

    trajectory = builder.AddNamedSystem(
        "trajectory_generator", TrajectoryGenerator(period=controller.period)
    )
    filters = _add_ft_filters(builder, scenario, robot, S)

    scale = _velocity_scale(scenario, scenario.harvest.held)
    ctrl = builder.AddNamedSystem(
        "hqp_controller", HQPControllerSystem(robot, controller, home, scenario.hierarchy, scale)
    )
    builder.Connect(q, ctrl.GetInputPort("joint_position_measured"))
    builder.Connect(
        S.GetOutputPort("head_position_measured"), ctrl.GetInputPort("head_position_measured")
    )
    if hardware:
        builder.Connect(S.GetOutputPort("watchdog_tripped"), ctrl.GetInputPort("state_stale"))
    builder.Connect(
        ctrl.GetOutputPort("joint_velocity_command"), S.GetInputPort("joint_velocity_command")
    )

    harvest = scenario.harvest
    if not harvest.head_position and bunches:
        # Look at the middle of the row's bunches from the home pose.
        plant_context = robot_plant.CreateDefaultContext()
        robot_plant.SetPositions(
            plant_context, robot_instance, _robot_positions(robot_plant, robot_instance, home)
        )
        middle = np.mean([b.peduncle_top for b in bunches], axis=0)
        head = aim_head_camera(robot_plant, plant_context, robot_instance, middle)
        harvest = dataclasses.replace(harvest, head_position=[float(v) for v in head])
    fsm = builder.AddNamedSystem(
        "harvest_fsm",
        HarvestFSM(
            harvest, home_tcp_in_base(robot), torso_axis_in_base(robot_plant, robot_instance)
        ),
    )
    builder.Connect(q, fsm.GetInputPort("joint_position_measured"))
    builder.Connect(
        fsm.GetOutputPort("perception_request"), perception.GetInputPort("perception_request")
    )
    builder.Connect(perception.GetOutputPort("detections"), fsm.GetInputPort("detections"))
    builder.Connect(
        perception.GetOutputPort("detections_request_id"), fsm.GetInputPort("detections_request_id")
    )
    builder.Connect(
        fsm.GetOutputPort("head_position_command"), S.GetInputPort("head_position_command")
    )
    builder.Connect(fsm.GetOutputPort("mode"), ctrl.GetInputPort("mode"))

    operator = builder.AddNamedSystem("human_operator", HumanOperator(scenario.operator))
    truth = builder.AddNamedSystem("true_peduncle", TruePeduncle(bunches))
    builder.Connect(fsm.GetOutputPort("bunch"), truth.GetInputPort("bunch"))
    builder.Connect(fsm.GetOutputPort("help_request"), operator.GetInputPort("help_request"))
    speaker = builder.AddNamedSystem("speaker", Speaker())
    builder.Connect(fsm.GetOutputPort("help_request"), speaker.GetInputPort("help_request"))

    for s in SIDES:
        X = ee.GetOutputPort(f"X_WE_measured_{s}")
        builder.Connect(X, trajectory.GetInputPort(f"X_WE_measured_{s}"))
        builder.Connect(X, fsm.GetInputPort(f"X_WE_measured_{s}"))
        builder.Connect(X, operator.GetInputPort(f"X_WE_measured_{s}"))
        builder.Connect(truth.GetOutputPort("target_W"), operator.GetInputPort(f"target_W_{s}"))
        builder.Connect(fsm.GetOutputPort(f"goal_{s}"), trajectory.GetInputPort(f"goal_{s}"))
        for n in ("pose_desired", "V_WE_desired", "A_WE_desired"):
            builder.Connect(trajectory.GetOutputPort(f"{n}_{s}"), ctrl.GetInputPort(f"{n}_{s}"))
        builder.Connect(
            trajectory.GetOutputPort(f"segment_done_{s}"), fsm.GetInputPort(f"segment_done_{s}")
        )
        builder.Connect(
            filters[s].GetOutputPort("wrench_W_external"),
            ctrl.GetInputPort(f"wrench_W_external_{s}"),
        )
        builder.Connect(filters[s].GetOutputPort("contact"), fsm.GetInputPort(f"contact_{s}"))
        builder.Connect(
            fsm.GetOutputPort(f"payload_mass_added_{s}"),
            filters[s].GetInputPort("payload_mass_added"),
        )
        builder.Connect(fsm.GetOutputPort(f"tool_command_{s}"), S.GetInputPort(f"tool_command_{s}"))
        builder.Connect(
            operator.GetOutputPort(f"wrench_external_W_{s}"),
            S.GetInputPort(f"wrench_external_W_{s}"),
        )

    systems = {
        "station": S,
        "end_effector_poses": ee,
        "perception": perception,
        "trajectory_generator": trajectory,
        "hqp_controller": ctrl,
        "harvest_fsm": fsm,
        "human_operator": operator,
        **{f"ft_filter_{s}": filters[s] for s in SIDES},
    }
    extra = {
        "fsm_phase": fsm.GetOutputPort("fsm_phase"),
        "mode": fsm.GetOutputPort("mode"),
        "bunch_status": S.GetOutputPort("bunch_status"),
    }
    loggers, visualizer = _add_logging(
        builder,
        scenario,
        S,
        ctrl,
        ee,
        trajectory,
        filters,
        operator,
        extra,
        meshcat if station is not None else None,
    )
    diagram = builder.Build()
    diagram.set_name("canopies_harvest")
    return HarvestDiagram(diagram, station, systems, loggers, visualizer)


class SinusoidalPosture(LeafSystem):
    """Section 6.1.1's lowest-level motion: q_d = 3 sin(2π t / 25) and q̇_d = 0.75 sin(2π t / 25)
    on every arm joint, the torso held at ``q16_home``'s values (``posture_reference`` layout:
    q_d (16) then q̇_d (16), torso and arms)."""

    def __init__(self, q16_home: np.ndarray, amplitude=3.0, rate_amplitude=0.75, period=25.0):
        super().__init__()
        self._home = np.asarray(q16_home, float)
        self._args = (amplitude, rate_amplitude, period)
        self.DeclareVectorOutputPort("posture_reference", 32, self._calc)

    def _calc(self, context, out):
        amplitude, rate_amplitude, period = self._args
        s = np.sin(2 * np.pi * context.get_time() / period)
        q = self._home.copy()
        q[2:] = amplitude * s
        rate = np.zeros(16)
        rate[2:] = rate_amplitude * s
        out.SetFromVector(np.concatenate((q, rate)))


def build_lab_diagram(scenario: Scenario, meshcat: Meshcat | None = None) -> HarvestDiagram:
    """Section 6.1's laboratory validations: the station, measured tool poses, a trajectory
    generator holding both tools where they start, the wrist F/T filters, the HQP controller
    with the scenario's hierarchy, and the operator's scripted pushes; for ``kind: safety`` the
    sinusoidal posture target. No perception and no FSM: the arms in ``lab.guided`` are
    hand-guided for the whole run."""
    robot, controller = resolve(scenario)
    builder = DiagramBuilder()
    station_diagram, station = make_station(scenario, robot)  # the lab's pushes need the plant
    S = builder.AddNamedSystem("station", station_diagram)
    home = home_positions(robot, scenario.initial_base_pose)
    q = S.GetOutputPort("joint_position_measured")
    ee = builder.AddNamedSystem("end_effector_poses", EndEffectorPoses(robot))
    builder.Connect(q, ee.GetInputPort("joint_position_measured"))
    trajectory = builder.AddNamedSystem(
        "trajectory_generator", TrajectoryGenerator(period=controller.period)
    )
    scale = _velocity_scale(scenario, scenario.lab.held)
    ctrl = builder.AddNamedSystem(
        "hqp_controller", HQPControllerSystem(robot, controller, home, scenario.hierarchy, scale)
    )
    builder.Connect(q, ctrl.GetInputPort("joint_position_measured"))
    builder.Connect(
        S.GetOutputPort("head_position_measured"), ctrl.GetInputPort("head_position_measured")
    )
    builder.Connect(
        ctrl.GetOutputPort("joint_velocity_command"), S.GetInputPort("joint_velocity_command")
    )
    mode = builder.AddNamedSystem(
        "mode", ConstantVectorSource(np.array([float(s in scenario.lab.guided) for s in SIDES]))
    )
    builder.Connect(mode.get_output_port(), ctrl.GetInputPort("mode"))
    if scenario.lab.kind == "safety":
        posture = builder.AddNamedSystem("sinusoidal_posture", SinusoidalPosture(home[3:]))
        builder.Connect(posture.get_output_port(), ctrl.GetInputPort("posture_reference"))
    operator = builder.AddNamedSystem(
        "human_operator", HumanOperator(scenario.lab.operator, scenario.lab.pushes)
    )
    zeros = builder.AddNamedSystem("zeros", ConstantVectorSource(np.zeros(2)))
    builder.Connect(zeros.get_output_port(), S.GetInputPort("head_position_command"))
    filters = _add_ft_filters(builder, scenario, robot, S)
    for s in SIDES:
        builder.Connect(
            filters[s].GetOutputPort("wrench_W_external"),
            ctrl.GetInputPort(f"wrench_W_external_{s}"),
        )
        X = ee.GetOutputPort(f"X_WE_measured_{s}")
        builder.Connect(X, trajectory.GetInputPort(f"X_WE_measured_{s}"))
        builder.Connect(X, operator.GetInputPort(f"X_WE_measured_{s}"))
        for n in ("pose_desired", "V_WE_desired", "A_WE_desired"):
            builder.Connect(trajectory.GetOutputPort(f"{n}_{s}"), ctrl.GetInputPort(f"{n}_{s}"))
        builder.Connect(
            operator.GetOutputPort(f"wrench_external_W_{s}"),
            S.GetInputPort(f"wrench_external_W_{s}"),
        )
        tools = builder.AddNamedSystem(f"tools_{s}", ConstantVectorSource(np.zeros(2)))
        builder.Connect(tools.get_output_port(), S.GetInputPort(f"tool_command_{s}"))
        target = builder.AddNamedSystem(f"no_target_{s}", ConstantVectorSource(np.zeros(3)))
        builder.Connect(target.get_output_port(), operator.GetInputPort(f"target_W_{s}"))
    loggers, visualizer = _add_logging(
        builder,
        scenario,
        S,
        ctrl,
        ee,
        trajectory,
        filters,
        operator,
        {"mode": mode.get_output_port()},
        meshcat,
    )
    diagram = builder.Build()
    diagram.set_name(f"canopies_lab_{scenario.lab.kind}")
    systems = {
        "station": S,
        "hqp_controller": ctrl,
        "human_operator": operator,
        "end_effector_poses": ee,
        **{f"ft_filter_{s}": filters[s] for s in SIDES},
    }
    return HarvestDiagram(diagram, station, systems, loggers, visualizer)
