"""The hardware twin: the LCM interface has the station's ports, carries commands and state
faithfully, drives the simulated robot from another process, and stops it when the link dies.

Everything that compares trajectories runs in one process on a ``memq://`` LCM, in simulated
time, so no load on the machine can change its result; the two tests over UDP between two
processes at real-time rate (the interface alone, and ``canopies-drake run --hardware``) check
only what holds at any speed. The real-time figures (lag,
jitter, the watchdog's trip time) are ``bench/lcm_twin.py``'s."""

import json

import numpy as np
import pytest
from drake import lcmt_drake_signal, lcmt_force_torque
from pydrake.lcm import DrakeLcm, DrakeLcmParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.lcm import ApplyLcmBusConfig
from pydrake.systems.primitives import LogVectorOutput

from canopies_drake.joint_order import COMMANDED_VELOCITIES, SIDES
from canopies_drake.robot_config import load_robot_config
from canopies_drake.station.hardware import (
    COMMAND_COORDS,
    JOINT_STATE_COORDS,
    WRENCH_FIELDS,
    Channels,
    make_hardware_interface,
    make_station,
)
from canopies_drake.station.lcm_bridge import make_lcm_bridge
from tests.station.twin import (
    INPUT_SIZES,
    JOINT_Q,
    OMEGA,
    PERIOD,
    STEP,
    TIMEOUT,
    BridgeProcess,
    Recorder,
    controller_sources,
    fit_shift,
    reference_trajectory,
    run_controller,
    scenario,
    velocity_command,
)


def vector_ports(system) -> dict[tuple[str, str], int]:
    ports = {}
    for kind, count, get in (
        ("input", system.num_input_ports(), system.get_input_port),
        ("output", system.num_output_ports(), system.get_output_port),
    ):
        for i in range(count):
            port = get(i)
            if port.get_data_type() == PortDataType.kVectorValued:
                ports[kind, port.get_name()] = port.size()
    return ports


class FakeRobot:
    """Publishes joint state and wrenches on a memq LCM, stamped with a clock of its own."""

    def __init__(self, lcm, channels: Channels, clock_offset=1000.0):
        self.lcm, self.channels, self.offset = lcm, channels, clock_offset
        self.q = np.linspace(-1, 1, 19)
        self.v = np.linspace(0.1, 0.5, 19)
        self.head = np.array([0.2, -0.3])
        self.wrench = {"left": np.arange(1.0, 7.0), "right": -np.arange(1.0, 7.0)}

    def publish(self, t, state=True, wrenches=True, coord=JOINT_STATE_COORDS):
        stamp = int((t + self.offset) * 1e6)
        if state:
            msg = lcmt_drake_signal()
            msg.dim = len(coord)
            msg.val = [*self.q, *self.v, *self.head]
            msg.coord = list(coord)
            msg.timestamp = stamp
            self.lcm.Publish(self.channels.joint_state, msg.encode())
        if wrenches:
            for side in SIDES:
                msg = lcmt_force_torque()
                msg.timestamp = stamp
                for name, value in zip(WRENCH_FIELDS, self.wrench[side], strict=True):
                    setattr(msg, name, value)
                self.lcm.Publish(self.channels.wrench_S(side), msg.encode())


class MemqRig:
    """The interface on a memq LCM with fixed inputs, stepped by hand against a fake robot."""

    def __init__(self, inputs=None):
        self.lcm = DrakeLcm("memq://")
        self.channels = Channels()
        self.interface = make_hardware_interface(
            lcm=self.lcm, bunch_status_size=6, publish_period=PERIOD, watchdog_timeout=TIMEOUT
        )
        self.robot = FakeRobot(self.lcm, self.channels)
        self.recorder = Recorder(
            self.lcm, {self.channels.command(p): lcmt_drake_signal for p in COMMAND_COORDS}
        )
        self.context = self.interface.CreateDefaultContext()
        inputs = inputs or {}
        for name, size in INPUT_SIZES.items():
            value = inputs.get(name, np.zeros(size))
            self.interface.GetInputPort(name).FixValue(self.context, value)
        self.simulator = Simulator(self.interface, self.context)
        self.simulator.Initialize()

    def step(self, **publish):
        """The robot publishes (unless told not to), then the interface runs one period."""
        if publish.pop("publish", True):
            self.robot.publish(self.context.get_time(), **publish)
        self.simulator.AdvanceTo(self.context.get_time() + PERIOD)

    def out(self, name):
        return self.interface.GetOutputPort(name).Eval(self.context).copy()

    def tripped(self) -> bool:
        return bool(self.out("watchdog_tripped")[0])

    def commands(self, port="joint_velocity_command"):
        return [m for _, m in self.recorder.messages[self.channels.command(port)]]


# (a) one process, memq


def test_interface_ports_match_the_simulated_station():
    """Every vector port of the simulated station, by name and size, and only watchdog_tripped
    on top; robot_state is there only when asked for."""
    robot = load_robot_config()
    sim, station = make_station(scenario(), robot)
    hardware, none = make_station(scenario(), robot, hardware=True, lcm=DrakeLcm("memq://"))
    assert station.diagram is sim and none is None
    with pytest.raises(TypeError, match="for hardware=True"):  # LCM options need hardware
        make_station(scenario(), robot, watchdog_timeout=0.2)
    sim_ports = vector_ports(sim)
    assert ("output", "robot_state") in sim_ports and ("output", "bunch_status") in sim_ports
    assert vector_ports(hardware) == {**sim_ports, ("output", "watchdog_tripped"): 1}

    bare = make_hardware_interface(lcm=DrakeLcm("memq://"), bunch_status_size=6)
    expected = {k: n for k, n in sim_ports.items() if k != ("output", "robot_state")}
    assert vector_ports(bare) == {**expected, ("output", "watchdog_tripped"): 1}
    assert not bare.GetOutputPort("bunch_status").Eval(bare.CreateDefaultContext()).any()


def test_commands_are_published_with_their_values_and_layout():
    inputs = {
        "joint_velocity_command": np.linspace(-0.4, 0.5, 18),
        "head_position_command": np.array([0.1, -0.2]),
        "tool_command_left": np.array([0.25, 0.0]),
        "tool_command_right": np.array([1.0, 0.75]),
    }
    rig = MemqRig(inputs)
    for _ in range(10):
        rig.step()
    for port, value in inputs.items():
        messages = rig.commands(port)
        assert len(messages) >= 8, port
        last = messages[-1]
        assert last.coord == list(COMMAND_COORDS[port])
        np.testing.assert_array_equal(last.val, value, err_msg=port)
        stamps = np.array([m.timestamp for m in messages]) * 1e-6
        np.testing.assert_allclose(np.diff(stamps), PERIOD, atol=1e-9)  # the controller's clock
    assert rig.commands()[-1].coord == list(COMMANDED_VELOCITIES)


def test_robot_messages_appear_on_the_outputs():
    rig = MemqRig()
    for _ in range(3):
        rig.step()
    robot = rig.robot
    np.testing.assert_array_equal(rig.out("joint_position_measured"), robot.q)
    np.testing.assert_array_equal(rig.out("joint_velocity_measured"), robot.v)
    np.testing.assert_array_equal(rig.out("head_position_measured"), robot.head)
    for side in SIDES:
        np.testing.assert_array_equal(rig.out(f"wrench_S_{side}"), robot.wrench[side])
    robot.q = robot.q + 0.5
    rig.step()
    rig.step()
    np.testing.assert_array_equal(rig.out("joint_position_measured"), robot.q)


def test_a_robot_with_another_joint_order_is_refused():
    rig = MemqRig()
    swapped = list(JOINT_STATE_COORDS)
    swapped[5], swapped[6] = swapped[6], swapped[5]
    rig.step(coord=swapped)
    rig.step(coord=swapped)
    with pytest.raises(ValueError, match="joint order"):
        rig.out("joint_position_measured")


def test_watchdog_in_simulated_time():
    """Tripped before the first state; passes the command while state and wrenches flow; trips
    within (timeout, timeout + 2 periods] when either stops; recovers when they resume."""
    command = velocity_command()
    rig = MemqRig({"joint_velocity_command": command})
    assert rig.tripped()
    rig.step(publish=False)
    assert rig.tripped() and not np.any(rig.commands()[-1].val)

    for _ in range(10):
        rig.step()
    assert not rig.tripped()
    np.testing.assert_array_equal(rig.commands()[-1].val, command)

    for silent in ({"state": False}, {"wrenches": False}):
        last = rig.context.get_time() - PERIOD  # the last message the interface saw
        trip = None
        while rig.context.get_time() < last + 3 * TIMEOUT:
            rig.step(**silent)
            if trip is None and rig.tripped():
                trip = rig.context.get_time()
        assert trip is not None, silent
        assert TIMEOUT < trip - last <= TIMEOUT + 2 * PERIOD + 1e-9, (silent, trip - last)
        late = [m for m in rig.commands() if m.timestamp * 1e-6 > trip + PERIOD]
        assert late and not any(np.any(m.val) for m in late), silent
        for _ in range(3):
            rig.step()
        assert not rig.tripped()
        np.testing.assert_array_equal(rig.commands()[-1].val, command)


@pytest.mark.parametrize("bus", ["drake_lcm", "lcm_buses"])
def test_closed_loop_over_memq_matches_the_station(bus):
    """The interface and the bridge in one diagram on one memq LCM (no wall clock), given as
    a DrakeLcm or as Drake's LcmBuses (ApplyLcmBusConfig, as hardware_sim does, with a channel
    suffix): the trajectory lags the direct one only by the message path, a few ms."""
    robot = load_robot_config()
    builder = DiagramBuilder()
    if bus == "drake_lcm":
        lcm = DrakeLcm("memq://")
    else:
        params = DrakeLcmParams(lcm_url="memq://", channel_suffix="_ROBOT2")
        lcm = ApplyLcmBusConfig({"default": params}, builder)
    bridge, _ = make_lcm_bridge(scenario(), robot, lcm=lcm, publish_period=PERIOD)
    builder.AddNamedSystem("bridge", bridge)
    interface = builder.AddNamedSystem(
        "interface", make_hardware_interface(lcm=lcm, bunch_status_size=6, publish_period=PERIOD)
    )
    controller = controller_sources(builder, interface)
    log = LogVectorOutput(interface.GetOutputPort("joint_position_measured"), builder, PERIOD)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_context()
    # Settle the robot at home before the controller's command starts, as for the reference.
    switch = controller.GetMyMutableContextFromRoot(context)
    controller.get_mutable_source_value(switch).set_value(np.zeros(18))
    simulator.Initialize()
    # Between events, so the command published at 0.5 s is already the new one.
    simulator.AdvanceTo(0.5 - PERIOD / 2)
    controller.get_mutable_source_value(switch).set_value(velocity_command())
    simulator.AdvanceTo(1.5)
    t_log = log.FindLog(context).sample_times()
    q_log = log.FindLog(context).data().T
    keep = t_log >= 0.5 - 1e-9
    times, q_lcm = t_log[keep] - 0.5, q_log[keep]
    reference = reference_trajectory(1.0)
    lag, residual = fit_shift(times, q_lcm, reference, np.arange(0.0, 0.1, 0.0005))
    error = np.abs(q_lcm - reference[1][::5][: len(times)]).max()
    print(
        f"\nmemq closed loop: lag {lag * 1e3:.1f} ms, max error {error * 1e3:.2f} mrad, "
        f"residual after the lag {residual * 1e3:.3f} mrad"
    )
    assert q_lcm[-1, JOINT_Q] - q_lcm[0, JOINT_Q] > 0.9 * OMEGA * 1.0
    # A command is applied within one bridge step; the logged state is at most one publish
    # period old when polled, and the log samples it one controller step later.
    assert 0 <= lag <= 2 * PERIOD + STEP
    assert error <= OMEGA * (2 * PERIOD + STEP)
    assert residual < 1e-3


def test_bridge_stops_the_robot_without_commands_and_takes_simulated_pushes():
    """The robot side alone on memq, fed by a fake controller: it moves while commands come,
    stops within its command timeout when they stop, and a push on the simulation-only channel
    shows up in the published wrist wrench."""
    lcm = DrakeLcm("memq://")
    channels = Channels()
    bridge, _ = make_lcm_bridge(scenario(), load_robot_config(), lcm=lcm, publish_period=PERIOD)
    recorder = Recorder(
        lcm, {channels.joint_state: lcmt_drake_signal, channels.wrench_S("left"): lcmt_force_torque}
    )
    simulator = Simulator(bridge)
    context = simulator.get_context()
    simulator.Initialize()
    tripped = bridge.GetOutputPort("command_watchdog_tripped")

    def command(value):
        msg = lcmt_drake_signal()
        msg.dim, msg.val = 18, list(value)
        msg.coord = list(COMMANDED_VELOCITIES)
        msg.timestamp = int(context.get_time() * 1e6)
        lcm.Publish(channels.command("joint_velocity_command"), msg.encode())

    def latest_velocity():
        return np.array(recorder.messages[channels.joint_state][-1][1].val[19:38])

    def latest_force():
        msg = recorder.messages[channels.wrench_S("left")][-1][1]
        return np.array([msg.fx, msg.fy, msg.fz])

    simulator.AdvanceTo(0.2)
    assert tripped.Eval(context)[0] == 1  # no command yet
    for _ in range(30):
        command(velocity_command())
        simulator.AdvanceTo(context.get_time() + PERIOD)
    assert tripped.Eval(context)[0] == 0
    assert latest_velocity()[JOINT_Q] == pytest.approx(OMEGA, rel=0.05)
    stop = context.get_time()
    simulator.AdvanceTo(stop + TIMEOUT + 2 * PERIOD)
    assert tripped.Eval(context)[0] == 1
    simulator.AdvanceTo(stop + 0.4)
    assert np.abs(latest_velocity()).max() < 0.01

    before = latest_force()
    push = lcmt_force_torque()
    push.fx, push.fz = 6.0, -8.0  # 10 N
    lcm.Publish(channels.sim_wrench_external_W("left"), push.encode())
    simulator.AdvanceTo(context.get_time() + 0.3)
    assert np.linalg.norm(latest_force() - before) == pytest.approx(10.0, rel=0.05)


# Two processes over UDP multicast loopback


def test_two_processes_over_udp_drive_the_robot_and_a_dead_link_stops_it():
    """The bridge in a subprocess, the interface here at real-time rate: the robot's state
    arrives, the commanded joint moves the way it is commanded, and once the bridge is killed
    the watchdog trips and every later command is zero. How fast and how exactly depends on
    the machine's load, so this asserts neither (bench/lcm_twin.py measures both)."""
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.params)
        command_channel = Channels().command("joint_velocity_command")
        recorder = Recorder(lcm, {command_channel: lcmt_drake_signal})
        run = run_controller(bridge, lcm, 2.0, kill_at=1.0)
        assert bridge.process.poll() is not None
    before_kill = run.times <= run.kill_time
    moved = run.q[before_kill][-1, JOINT_Q] - run.q[0, JOINT_Q]
    assert moved > 0.03 * OMEGA, f"the commanded joint moved {moved:.4f} rad"
    others = np.delete(run.q[before_kill] - run.q[0], JOINT_Q, axis=1)
    assert np.abs(others).max() < 0.01  # ... and nothing else did
    after = run.times > run.kill_time
    assert run.tripped[after].any()
    trip = run.times[after][np.argmax(run.tripped[after] > 0.5)]
    messages = recorder.messages[command_channel]
    commands = [(m.timestamp * 1e-6, np.array(m.val)) for _, m in messages]
    assert any(t > trip for t, _ in commands)
    assert all(not v.any() for t, v in commands if t > trip + PERIOD)


def test_run_hardware_drives_the_bridge_and_writes_a_run_folder(tmp_path, capsys):
    """``canopies-drake run SCENARIO --hardware`` against the bridge in a subprocess: the
    controller side's run folder, marked hardware, with the robot's state logged, and
    ``bunches_in_box`` unknown (the controller does not see into the box). Real time over UDP:
    what the robot did depends on the machine's load, so only that the link worked is
    asserted."""
    from canopies_drake.cli import main

    overrides = ["perception=scripted"]
    with BridgeProcess("autonomous_harvest", overrides) as bridge:
        lcm = DrakeLcm(bridge.params)
        bridge.wait_until_steady(lcm, Channels().joint_state)
        args = ["run", "autonomous_harvest", "--hardware", "--lcm-url", bridge.params.lcm_url]
        args += ["--set", f"lcm_buses.default.channel_suffix={bridge.params.channel_suffix}"]
        args += [a for o in [*overrides, "duration=1.5"] for a in ("--set", o)]
        rc = main([*args, "--out", str(tmp_path), "--name", "hw", "--no-progress"])
    assert rc == 0, capsys.readouterr().err
    folder = tmp_path / "hw"
    assert not (folder / "recording.html").exists()  # no simulated scene to record
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["hardware"] is True and summary["interrupted"] is None
    assert summary["verdict"]["bunches_in_box"] is None and "bunches_released" in summary["verdict"]
    assert summary["bunches"] == {"bunch_a": None}
    q = np.load(folder / "timeseries.npz")["joint_position_measured"]
    assert len(q) > 100 and np.abs(q).max() > 0.1  # the robot's pose, not the zeros of no link
    assert "recording:" not in capsys.readouterr().out
