"""The HQP controller system in closed loop with the simulated station."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from canopies_drake.robot_model import home_positions
from canopies_drake.scenarios import load_scenario, resolve
from canopies_drake.station.sim_station import make_simulated_station
from canopies_drake.systems.end_effectors import EndEffectorPoses
from canopies_drake.systems.hqp_controller import HQPControllerSystem
from canopies_drake.systems.trajectory_generator import TrajectoryGenerator
from canopies_drake.trajectory import TrajectoryRequest

SIDES = ("left", "right")


class Loop:
    """Station + measured tool poses + trajectory generator + controller."""

    def __init__(self):
        scenario = load_scenario("home_pose")
        scenario.station.wrist_ft.force_noise_std = 0.0
        scenario.station.wrist_ft.torque_noise_std = 0.0
        scenario.vineyard.bunches = []
        robot, controller = resolve(scenario)
        builder = DiagramBuilder()
        station = make_simulated_station(scenario, robot).diagram
        builder.AddNamedSystem("station", station)
        self.ctrl = builder.AddNamedSystem(
            "controller", HQPControllerSystem(robot, controller, home_positions(robot))
        )
        self.ee = builder.AddNamedSystem("ee", EndEffectorPoses(robot))
        self.tg = builder.AddNamedSystem("trajectory", TrajectoryGenerator())
        q = station.GetOutputPort("joint_position_measured")
        builder.Connect(q, self.ee.GetInputPort("joint_position_measured"))
        builder.Connect(q, self.ctrl.GetInputPort("joint_position_measured"))
        builder.Connect(
            station.GetOutputPort("head_position_measured"),
            self.ctrl.GetInputPort("head_position_measured"),
        )
        for s in SIDES:
            builder.Connect(
                self.ee.GetOutputPort(f"X_WE_measured_{s}"),
                self.tg.GetInputPort(f"X_WE_measured_{s}"),
            )
            for n in ("pose_desired", "V_WE_desired", "A_WE_desired"):
                builder.Connect(
                    self.tg.GetOutputPort(f"{n}_{s}"), self.ctrl.GetInputPort(f"{n}_{s}")
                )
        builder.Connect(
            self.ctrl.GetOutputPort("joint_velocity_command"),
            station.GetInputPort("joint_velocity_command"),
        )
        for name, _size in (
            ("head_position_command", 2),
            ("tool_command_left", 2),
            ("tool_command_right", 2),
            ("wrench_external_W_left", 6),
            ("wrench_external_W_right", 6),
        ):
            builder.ExportInput(station.GetInputPort(name), name)
        for s in SIDES:
            builder.ExportInput(self.ctrl.GetInputPort(f"wrench_W_external_{s}"), f"wrench_{s}")
            builder.ExportInput(self.tg.GetInputPort(f"goal_{s}"), f"goal_{s}")
        builder.ExportInput(self.ctrl.GetInputPort("mode"), "mode")
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.fixed = {}
        for i in range(self.diagram.num_input_ports()):
            port = self.diagram.get_input_port(i)
            if port.get_data_type().name == "kVectorValued":
                self.fixed[port.get_name()] = port.FixValue(self.context, np.zeros(port.size()))
        for s in SIDES:
            self.goal(s, TrajectoryRequest())
        self.sim = Simulator(self.diagram, self.context)
        self.sim.Initialize()

    def set(self, name, value):
        self.fixed[name].GetMutableData().set_value(np.asarray(value, float))

    def goal(self, side, request):
        self.diagram.GetInputPort(f"goal_{side}").FixValue(self.context, request)

    def pose(self, side):
        return (
            self.ee.GetOutputPort(f"pose_measured_{side}")
            .Eval(self.ee.GetMyContextFromRoot(self.context))
            .copy()
        )

    def out(self, name):
        return (
            self.ctrl.GetOutputPort(name).Eval(self.ctrl.GetMyContextFromRoot(self.context)).copy()
        )

    def out_value(self, name):
        """An abstract output port's value."""
        return self.ctrl.GetOutputPort(name).Eval(self.ctrl.GetMyContextFromRoot(self.context))

    def advance(self, dt):
        self.sim.AdvanceTo(self.context.get_time() + dt)


@pytest.fixture(scope="module")
def loop():
    return Loop()


def test_holds_home_then_tracks_a_trajectory_and_keeps_the_base_still(loop):
    start = {s: loop.pose(s) for s in SIDES}
    loop.advance(0.5)
    for s in SIDES:
        # The servos sag ~1 mm under gravity at start-up; the admittance pulls the tool back.
        np.testing.assert_allclose(loop.pose(s)[:3], start[s][:3], atol=2e-3)
    goal = start["left"][:3] + [0.05, 0.10, 0.10]
    loop.goal("left", TrajectoryRequest(1, [(goal, start["left"][3:])]))
    loop.advance(2.5)
    np.testing.assert_allclose(loop.pose("left")[:3], goal, atol=1e-3)
    np.testing.assert_allclose(loop.pose("right")[:3], start["right"][:3], atol=2e-3)
    status = loop.out("solver_status")
    assert status[0] < 3  # not a failure
    assert np.min(loop.out("cbf_values")) >= -1e-3
    q = (
        loop.diagram.GetSubsystemByName("station")
        .GetOutputPort("joint_position_measured")
        .Eval(loop.diagram.GetSubsystemByName("station").GetMyContextFromRoot(loop.context))
    )
    assert abs(q[2]) < 0.02 and np.linalg.norm(q[:2]) < 0.02  # the base barely moved


def test_guided_mode_follows_a_push_and_switching_back_is_continuous(loop):
    loop.set("mode", [0.0, 1.0])  # right arm guided
    before = loop.pose("right")
    loop.set("wrench_right", [0.0, -8.0, 0.0, 0.0, 0.0, 0.0])  # push toward −y
    loop.advance(1.0)
    moved = loop.pose("right")[:3] - before[:3]
    assert moved[1] < -0.02  # moved with the push
    assert abs(moved[0]) < 0.3 * abs(moved[1]) and abs(moved[2]) < 0.3 * abs(moved[1])
    loop.set("wrench_right", np.zeros(6))
    loop.advance(1.0)  # the virtual damping stops it
    here = loop.pose("right")
    loop.advance(0.3)
    np.testing.assert_allclose(loop.pose("right")[:3], here[:3], atol=2e-3)
    # Back to autonomous with the reference restarted where the operator left the tool.
    loop.goal("right", TrajectoryRequest(7, [(here[:3], here[3:])], from_measured=True))
    command = loop.out("joint_velocity_command")
    loop.set("mode", [0.0, 0.0])
    # A guided arm is damped least squares, a tracking one exact (hqp.admittance): the command
    # moves by the damping's residual, a few hundredths of rad/s, and settles within 0.1 s.
    deviations = []
    for _ in range(10):
        loop.advance(0.01)
        deviations.append(np.abs(loop.out("joint_velocity_command") - command).max())
    assert max(deviations) < 0.1 and max(np.diff(deviations, prepend=0.0)) < 0.04
    assert np.abs(loop.out("joint_velocity_command")).max() < 0.01
    loop.advance(0.5)
    np.testing.assert_allclose(loop.pose("right")[:3], here[:3], atol=2e-3)


def test_the_head_angles_enter_every_tick(loop):
    """Turning the head moves its safety point: the controller's CBF values follow the measured
    head and match Drake's frame poses at those angles (canopies_drake.safety_audit)."""
    from canopies_drake.controller_config import load_controller_config
    from canopies_drake.robot_config import load_robot_config
    from canopies_drake.safety_audit import SafetyAudit

    station = loop.diagram.GetSubsystemByName("station")
    station_context = station.GetMyContextFromRoot(loop.context)
    audit = SafetyAudit(load_robot_config(), load_controller_config())
    names = loop.ctrl.cbf_names
    head_rows = [i for i, n in enumerate(names) if n.startswith("self_collisions[")]
    for head in ([0.0, 0.0], [0.9, -0.6]):
        loop.set("head_position_command", head)
        loop.advance(1.0)
        q = station.GetOutputPort("joint_position_measured").Eval(station_context)
        measured_head = station.GetOutputPort("head_position_measured").Eval(station_context)
        np.testing.assert_allclose(measured_head, head, atol=0.02)
        loop.advance(0.01)  # one tick at (nearly) that state
        h = loop.out("cbf_values")[head_rows]
        expected = audit(q, measured_head)
        pairs = [m for n, m in zip(expected.names, expected.margins, strict=True) if "pair:" in n]
        np.testing.assert_allclose(h, pairs, atol=2e-3)
    loop.set("head_position_command", [0.0, 0.0])
    loop.advance(1.0)


def test_a_non_finite_port_stops_the_robot_with_an_event_and_it_resumes(loop):
    loop.set("mode", [0.0, 0.0])
    loop.set("wrench_right", [np.nan] * 6)
    loop.advance(0.05)
    status = loop.out("solver_status")
    assert status[0] == 4  # protective stop
    assert np.array_equal(loop.out("joint_velocity_command"), np.zeros(18))
    events = loop.out_value("events")
    assert ("fault", "non_finite_input") in [(e.kind, e.fault) for e in events]
    assert any("wrench_W_external_right" in e.detail for e in events if e.kind == "fault")
    assert np.all(np.isfinite(loop.out("cbf_values")[1:]))  # recomputed, not stale
    loop.set("wrench_right", np.zeros(6))
    loop.advance(1.0)
    assert loop.out("solver_status")[0] < 3
    assert [e.kind for e in loop.out_value("events")][-1] == "resume"
