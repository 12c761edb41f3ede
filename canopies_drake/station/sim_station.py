"""The simulated robot station: robot and vineyard in a MultibodyPlant, with the robot's servos.

:func:`make_simulated_station` returns a Diagram whose ports are the ones the hardware
interface exposes too, so the controller is wired once (Drake's hardware_sim pattern):

.. code-block:: yaml

    name: station
    input_ports:
    - joint_velocity_command     # 18: base v, ω; torso yaw, lift; left 1..7; right 1..7
    - head_position_command      # 2: pan, tilt [rad]
    - tool_command_left          # 2: gripper closure, cutter closure in [0, 1]
    - tool_command_right
    - wrench_external_W_left     # 6: [f; τ] pushed on the tool at its TCP, in W (the operator)
    - wrench_external_W_right
    output_ports:
    - joint_position_measured    # 19: base x, y, yaw; torso yaw, lift; left 1..7; right 1..7
    - joint_velocity_measured    # 19, same layout
    - head_position_measured     # 2
    - wrench_S_left              # 6: raw wrist F/T, see canopies_drake.station.wrist_ft
    - wrench_S_right
    - bunch_status               # 2 per bunch: on_vine, held_by (0, 1 left, 2 right)
    - robot_state                # the robot instance's full [q; v] (27 + 27)
    - body_poses
    - query_object
    - contact_results

The plant is discrete (``station.time_step``) with a SAP-family contact approximation, which
the built-in joint PD needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import SceneGraph
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import MatrixGain

from canopies_drake.joint_order import (
    ARM_JOINTS,
    HEAD_JOINTS,
    MEASURED_JOINTS,
    SIDES,
    TORSO_JOINTS,
)
from canopies_drake.robot_config import RobotConfig
from canopies_drake.robot_model import home_positions, make_parser, robot_index_map
from canopies_drake.safety_geometry import register_safety_geometry
from canopies_drake.scenarios import Scenario, resolve
from canopies_drake.station.attachments import BunchAttachments
from canopies_drake.station.servos import VelocityServo
from canopies_drake.station.vineyard import BunchHandle, add_vineyard
from canopies_drake.station.wrist_ft import WristForceTorqueSensors


@dataclass
class Station:
    """The built station diagram and the handles a caller needs to set it up and inspect it."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: object
    bunches: list[BunchHandle]

    def set_robot_positions(self, context, q_measured_layout, head=(0.0, 0.0)) -> None:
        """Sets the robot's joints (19-vector, measured layout) and head in a diagram context."""
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        iq, _ = robot_index_map(self.plant, self.robot, MEASURED_JOINTS)
        ih, _ = robot_index_map(self.plant, self.robot, HEAD_JOINTS)
        q = self.plant.GetPositions(plant_context, self.robot)
        q[iq] = q_measured_layout
        q[ih] = head
        self.plant.SetPositions(plant_context, self.robot, q)


def _set_gains(plant: MultibodyPlant, robot_instance, scenario: Scenario) -> None:
    gains = scenario.station.servo
    groups = {"base_x": gains.base, "base_y": gains.base, "base_yaw": gains.base_yaw}
    groups.update({n: gains.torso for n in TORSO_JOINTS})
    groups.update({n: gains.arm for s in SIDES for n in ARM_JOINTS[s]})
    groups.update({n: gains.head for n in HEAD_JOINTS})
    # GetJointActuatorIndices(instance) is empty before Finalize; filter all actuators instead.
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        if actuator.model_instance() != robot_instance:
            continue
        kp, kd = groups.get(actuator.joint().name(), gains.tool)
        actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))


def _selector(rows: np.ndarray, cols: int, offset: int = 0) -> np.ndarray:
    S = np.zeros((len(rows), cols))
    S[np.arange(len(rows)), rows + offset] = 1.0
    return S


def make_simulated_station(scenario: Scenario, robot: RobotConfig) -> Station:
    """Builds the simulated station for ``scenario`` with the robot of ``robot``."""
    builder = DiagramBuilder()
    plant_config = MultibodyPlantConfig(
        time_step=scenario.station.time_step,
        discrete_contact_approximation=scenario.station.contact_approximation,
    )
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    (robot_instance,) = make_parser(plant).AddModels(url=robot.model_url)
    bunches = add_vineyard(plant, scenario.vineyard)
    _set_gains(plant, robot_instance, scenario)
    # The default context starts at home, so a fresh simulation starts at rest there.
    home = home_positions(robot, scenario.initial_base_pose)
    for name, value in zip(MEASURED_JOINTS, home, strict=True):
        plant.GetJointByName(name, robot_instance).set_default_positions([value])
    # Illustration only: Meshcat and its recordings show the safety tasks' walls and spheres.
    register_safety_geometry(plant, robot_instance, robot, resolve(scenario)[1])
    plant.Finalize()

    n_state = plant.num_multibody_states(robot_instance)
    nq = plant.num_positions(robot_instance)
    v_lo = [*robot.base.linear_velocity[:1], robot.base.angular_velocity[0]]
    v_hi = [*robot.base.linear_velocity[1:], robot.base.angular_velocity[1]]
    for name in TORSO_JOINTS + ARM_JOINTS["left"] + ARM_JOINTS["right"]:
        j = plant.GetJointByName(name, robot_instance)
        v_lo.append(j.velocity_lower_limits()[0])
        v_hi.append(j.velocity_upper_limits()[0])
    servo = builder.AddNamedSystem(
        "velocity_servo",
        VelocityServo(
            plant,
            robot_instance,
            v_lo,
            v_hi,
            period=scenario.station.time_step,
            max_tracking_error=scenario.station.servo.max_tracking_error,
        ),
    )
    robot_state = plant.get_state_output_port(robot_instance)
    builder.Connect(robot_state, servo.GetInputPort("robot_state"))
    builder.Connect(
        servo.GetOutputPort("desired_state"), plant.get_desired_state_input_port(robot_instance)
    )

    attachments = builder.AddNamedSystem(
        "bunch_attachments",
        BunchAttachments(
            plant,
            robot_instance,
            bunches,
            natural_frequency=scenario.station.attachment_frequency,
            capture_radius=scenario.station.grasp_capture_radius,
            time_step=scenario.station.time_step,
        ),
    )
    builder.Connect(plant.get_state_output_port(), attachments.GetInputPort("plant_state"))
    builder.Connect(
        attachments.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port()
    )

    ft = builder.AddNamedSystem(
        "wrist_ft_sensors",
        WristForceTorqueSensors(plant, robot_instance, scenario.station.wrist_ft),
    )
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))

    iq, iv = robot_index_map(plant, robot_instance, MEASURED_JOINTS)
    ih, _ = robot_index_map(plant, robot_instance, HEAD_JOINTS)
    for name, rows, offset in (
        ("joint_position_measured", iq, 0),
        ("joint_velocity_measured", iv, nq),
        ("head_position_measured", ih, 0),
    ):
        gain = builder.AddNamedSystem(name, MatrixGain(_selector(rows, n_state, offset)))
        builder.Connect(robot_state, gain.get_input_port())
        builder.ExportOutput(gain.get_output_port(), name)

    builder.ExportInput(servo.GetInputPort("joint_velocity_command"), "joint_velocity_command")
    builder.ExportInput(servo.GetInputPort("head_position_command"), "head_position_command")
    for side in SIDES:
        builder.ExportInput(servo.GetInputPort(f"tool_command_{side}"), f"tool_command_{side}")
        builder.ExportInput(
            attachments.GetInputPort(f"wrench_external_W_{side}"), f"wrench_external_W_{side}"
        )
        builder.ExportOutput(ft.GetOutputPort(f"wrench_S_{side}"), f"wrench_S_{side}")
    builder.ExportOutput(attachments.GetOutputPort("bunch_status"), "bunch_status")
    builder.ExportOutput(robot_state, "robot_state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")

    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, plant, scene_graph, robot_instance, bunches)
