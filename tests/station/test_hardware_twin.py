"""The hardware twin: the LCM interface has the station's ports, carries commands and state
faithfully, drives the simulated robot from another process, and stops it when the link dies."""

import os
import random
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

import numpy as np
import pytest
from drake import lcmt_drake_signal, lcmt_force_torque
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from canopies_drake.config import REPO_ROOT
from canopies_drake.joint_order import COMMANDED_VELOCITIES, SIDES, arm_slice
from canopies_drake.scenarios import load_robot_config, load_scenario
from canopies_drake.station.hardware import (
    COMMAND_COORDS,
    JOINT_STATE_COORDS,
    WRENCH_FIELDS,
    Channels,
    make_hardware_interface,
    make_station,
)
from canopies_drake.station.lcm_bridge import make_lcm_bridge

PERIOD = 0.01  # the controller's period: command publishing and the watchdog's check
TIMEOUT = 0.1
JOINT = arm_slice("left").start + 1  # left_arm_2 in the command layout
JOINT_Q = arm_slice("left", "measured").start + 1  # ... and in the measured layout
OMEGA = 0.3  # rad/s
INPUT_SIZES = {
    "joint_velocity_command": 18,
    "head_position_command": 2,
    "tool_command_left": 2,
    "tool_command_right": 2,
    "wrench_external_W_left": 6,
    "wrench_external_W_right": 6,
}


def scenario():
    s = load_scenario("home_pose")
    s.station.wrist_ft.force_noise_std = 0.0
    s.station.wrist_ft.torque_noise_std = 0.0
    return s


#: The bridge's plant step: a command reaches the robot at the next one.
STEP = scenario().station.time_step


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


def velocity_command(omega=OMEGA) -> np.ndarray:
    command = np.zeros(18)
    command[JOINT] = omega
    return command


class Recorder:
    """Decodes every message on some channels of ``lcm`` as it is handled."""

    def __init__(self, lcm, channels: dict[str, type]):
        self.messages = {c: [] for c in channels}
        for channel, lcm_type in channels.items():
            lcm.Subscribe(
                channel,
                lambda data, c=channel, t=lcm_type: self.messages[c].append(
                    (time.perf_counter(), t.decode(data))
                ),
            )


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
    sim = make_station(scenario(), robot)
    hardware = make_station(scenario(), robot, hardware=True, lcm=DrakeLcm("memq://"))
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


def reference_trajectory(duration, omega=OMEGA, settle=0.5, step=0.002):
    """The command applied straight to the simulated station, after the robot has settled at
    home as a long-running bridge has: joint positions every ``step`` from the onset."""
    diagram = make_station(scenario(), load_robot_config())
    context = diagram.CreateDefaultContext()
    ports = {
        n: diagram.GetInputPort(n).FixValue(context, np.zeros(k)) for n, k in INPUT_SIZES.items()
    }
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    simulator.AdvanceTo(settle)
    ports["joint_velocity_command"].GetMutableData().set_value(velocity_command(omega))
    times = np.arange(0.0, duration + 1e-9, step)
    q = []
    for t in times:
        simulator.AdvanceTo(settle + t)
        q.append(diagram.GetOutputPort("joint_position_measured").Eval(context).copy())
    return times, np.array(q)


def fit_shift(times, q, reference, shifts, skip=0.0):
    """The shift L (s) that best explains q(t) ≈ q_ref(t − L), and the largest remaining error
    (rad, all joints) over the samples with t − L >= ``skip``; q_ref holds its first value
    before 0 (the robot at rest)."""
    t_ref, q_ref = reference
    best = (np.nan, np.inf)
    for shift in shifts:
        valid = times - shift >= skip
        expected = np.column_stack(
            [np.interp(times[valid] - shift, t_ref, q_ref[:, j]) for j in range(q.shape[1])]
        )
        error = np.abs(q[valid] - expected).max()
        if error < best[1]:
            best = (shift, error)
    return best


def test_closed_loop_over_memq_matches_the_station():
    """The interface and the bridge in one diagram on one memq LCM (no wall clock): the
    trajectory lags the direct one only by the message path, a few ms."""
    robot = load_robot_config()
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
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


def controller_sources(builder, interface):
    """Constant sources on every interface input; returns the velocity command's source."""
    velocity = None
    for name, size in INPUT_SIZES.items():
        value = velocity_command() if name == "joint_velocity_command" else np.zeros(size)
        source = builder.AddNamedSystem(f"{name}_source", ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), interface.GetInputPort(name))
        if name == "joint_velocity_command":
            velocity = source
    return velocity


# (b) and (c): two processes over UDP multicast loopback


class BridgeProcess:
    """``python -m canopies_drake.station.lcm_bridge`` on a fresh multicast port and channel
    prefix, always killed on exit."""

    def __init__(self):
        rng = random.Random(os.urandom(8))
        self.url = f"udpm://239.255.76.67:{rng.randint(20000, 60000)}?ttl=0"
        self.prefix = f"TEST{os.getpid()}_{rng.randint(0, 10**6)}_"
        self.log = tempfile.TemporaryFile(mode="w+")
        self.process = None

    def __enter__(self):
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "canopies_drake.station.lcm_bridge",
                "--scenario",
                "home_pose",
                "--set",
                "station.wrist_ft.force_noise_std=0",
                "--set",
                "station.wrist_ft.torque_noise_std=0",
                "--lcm-url",
                self.url,
                "--channel-prefix",
                self.prefix,
                "--realtime",
                "1.0",
                "--publish-period",
                str(PERIOD),
                "--duration",
                "60",  # a leaked bridge ends by itself
            ],
            cwd=REPO_ROOT,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        return self

    def output(self) -> str:
        self.log.seek(0)
        return self.log.read()

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(timeout=10)

    def __exit__(self, *exc):
        self.kill()
        self.log.close()

    def wait_until_steady(self, lcm, channel, timeout=20.0, window=0.5) -> None:
        """Until the bridge's state stamps have kept pace with the wall clock for ``window``
        seconds: its first moments (imports, first steps) run behind real time. Skips the test
        if the bridge runs but cannot keep real time (an overloaded machine measures nothing)."""
        arrivals = []
        lcm.Subscribe(
            channel,
            lambda data: arrivals.append(
                (time.perf_counter(), lcmt_drake_signal.decode(data).timestamp * 1e-6)
            ),
        )
        start = time.perf_counter()
        while time.perf_counter() - start < timeout:
            assert self.process.poll() is None, f"the bridge exited:\n{self.output()}"
            lcm.HandleSubscriptions(10)
            recent = [a for a in arrivals if a[0] > time.perf_counter() - window]
            if len(recent) >= 0.8 * window / PERIOD:
                offsets = np.array([w - s for w, s in recent])
                if np.ptp(offsets) < 0.02:
                    return
        last = np.array([a for a in arrivals if a[0] > time.perf_counter() - 2.0])
        assert len(last) > 1, f"no state from the bridge in {timeout} s:\n{self.output()}"
        require_real_time(np.ptp(last[:, 1]) / np.ptp(last[:, 0]))
        raise AssertionError(f"no steady state from the bridge in {timeout} s:\n{self.output()}")


def require_real_time(rate: float) -> None:
    """Skips a real-time comparison the machine could not run: this process fell behind real
    time, or other work kept every core busy (then the bridge, another process, can fall behind
    while this one keeps up)."""
    if rate < 0.95:
        pytest.skip(f"the machine is too loaded to run the bridge in real time (rate {rate:.2f})")
    load = os.getloadavg()[0]
    if load > (os.cpu_count() or 1):
        pytest.skip(f"the machine is too loaded to run the bridge in real time (load {load:.1f})")


def run_controller(bridge, lcm, duration, *, kill_at=None):
    """A constant velocity command through the interface, at real-time rate 1.0."""
    builder = DiagramBuilder()
    interface = builder.AddNamedSystem(
        "interface",
        make_hardware_interface(
            lcm=lcm,
            bunch_status_size=6,
            publish_period=PERIOD,
            watchdog_timeout=TIMEOUT,
            wait_for_state_timeout=10.0,
            channel_prefix=bridge.prefix,
        ),
    )
    controller_sources(builder, interface)
    q_log = LogVectorOutput(interface.GetOutputPort("joint_position_measured"), builder, PERIOD)
    w_log = LogVectorOutput(interface.GetOutputPort("watchdog_tripped"), builder, PERIOD)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    simulator.ResetStatistics()  # real-time pacing starts now, not before the wait for state
    start = time.perf_counter()
    kill_time = None
    if kill_at is not None:
        simulator.AdvanceTo(kill_at)
        bridge.kill()
        kill_time = simulator.get_context().get_time()
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    return SimpleNamespace(
        times=q_log.FindLog(context).sample_times(),
        q=q_log.FindLog(context).data().T,
        tripped=w_log.FindLog(context).data()[0],
        start=start,
        wall=time.perf_counter() - start,
        kill_time=kill_time,
    )


def test_two_processes_over_udp_match_the_station():
    """The bridge in a subprocess, driven at real-time rate over UDP multicast loopback, moves
    the arm exactly as the station driven directly does in the robot's clock, and within the
    message path's lag plus the measured wall-clock jitter in the controller's clock."""
    duration = 2.0
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.url)
        channels = Channels(bridge.prefix)
        bridge.wait_until_steady(lcm, channels.joint_state)
        recorder = Recorder(lcm, {channels.joint_state: lcmt_drake_signal})
        run = run_controller(bridge, lcm, duration)
        assert bridge.process.poll() is None, bridge.output()
    assert not run.tripped.any()
    assert abs(run.wall - duration) < 0.1
    reference = reference_trajectory(duration + 0.1)

    # The robot's clock: every state message against the station at the same time since the
    # command reached it (a shift fitted once), all joints.
    messages = [(w, m) for w, m in recorder.messages[channels.joint_state] if w >= run.start]
    stamps = np.array([m.timestamp * 1e-6 for _, m in messages])
    q_robot = np.array([m.val[:19] for _, m in messages])
    onset, fidelity = fit_shift(
        stamps, q_robot, reference, np.arange(stamps[0] - 0.05, stamps[0] + 0.15, 0.0005)
    )

    # The controller's clock: the interface's output logged every PERIOD. A command reaches the
    # robot within one bridge step (STEP); the state message is up to one publish period old
    # when it arrives, waits up to one controller step to be polled and is logged one step
    # later: STEP + 10 + 10 + 10 ms. Jitter: how far the state's arrival strayed from the robot's
    # clock (the bridge falling behind real time, or either process being late to poll).
    offsets = np.array([w - m.timestamp * 1e-6 for w, m in messages])
    jitter = np.ptp(offsets)
    path = STEP + 3 * PERIOD
    n = len(run.times)
    error = np.abs(run.q - reference[1][::5][:n]).max(axis=0)
    lag, residual = fit_shift(run.times, run.q, reference, np.arange(0.0, 0.2, 0.0005), 0.05)
    print(
        f"\nUDP two processes: {duration} s in {run.wall:.3f} s wall; robot clock: "
        f"{len(messages)} state messages within {fidelity * 1e3:.3f} mrad of the station; "
        f"controller clock: lag {lag * 1e3:.1f} ms, max error {error.max() * 1e3:.2f} mrad "
        f"(bound {OMEGA * (path + jitter) * 1e3 + 1:.2f}), residual after the lag "
        f"{residual * 1e3:.3f} mrad, arrival jitter {jitter * 1e3:.1f} ms"
    )
    # A DrakeLcm subscription holds one message between polls and keeps the newest, so when
    # two arrive within one controller step the older is never seen: not every stamp shows up.
    assert len(messages) >= 0.5 * duration / PERIOD
    assert fidelity < 1e-3
    require_real_time(np.ptp(stamps) / np.ptp([w for w, _ in messages]))
    moved = run.q[-1, JOINT_Q] - run.q[0, JOINT_Q]
    assert error.argmax() == JOINT_Q and moved > 0.9 * OMEGA * duration
    assert np.delete(error, JOINT_Q).max() < 2e-3
    assert 0 <= lag <= path + jitter
    assert error[JOINT_Q] <= OMEGA * (path + jitter) + 1e-3


def test_killing_the_bridge_trips_the_watchdog():
    """With the bridge process killed, the interface commands zero velocity within the watchdog
    timeout (plus one check period and one publish period)."""
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.url)
        channels = Channels(bridge.prefix)
        bridge.wait_until_steady(lcm, channels.joint_state)
        command_channel = channels.command("joint_velocity_command")
        recorder = Recorder(lcm, {command_channel: lcmt_drake_signal})
        kill_at = 0.5
        run = run_controller(bridge, lcm, 1.0, kill_at=kill_at)
        assert bridge.process.poll() is not None
    times, tripped, kill_time = run.times, run.tripped, run.kill_time
    assert tripped.any()
    trip = times[np.argmax(tripped > 0.5)]
    assert not tripped[times <= kill_time].any()
    assert tripped[times >= trip].all()
    commands = [
        (m.timestamp * 1e-6, np.array(m.val)) for _, m in recorder.messages[command_channel]
    ]
    zero_from = next(t for t, v in commands if t > kill_time and not v.any())
    print(
        f"\nbridge killed at {kill_time:.3f} s: watchdog output 1 from {trip:.3f} s "
        f"(+{(trip - kill_time) * 1e3:.0f} ms), first zero command at {zero_from:.3f} s "
        f"(+{(zero_from - kill_time) * 1e3:.0f} ms)"
    )
    assert all(np.array_equal(v, velocity_command()) for t, v in commands if t < kill_time)
    assert all(not v.any() for t, v in commands if t >= zero_from)
    # The last state came just before the kill; that the trip waits out the whole timeout after
    # it is checked in simulated time (test_watchdog_in_simulated_time).
    bound = TIMEOUT + 2 * PERIOD + 0.02  # timeout + check + publish periods + jitter
    assert trip - kill_time <= bound
    assert zero_from - kill_time <= bound
