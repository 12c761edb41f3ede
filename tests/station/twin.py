"""What the hardware-twin tests and ``bench/lcm_twin.py`` share: the scenario, a constant
velocity command on one joint and its reference trajectory on the simulated station, an LCM
message recorder, the bridge in a subprocess and a real-time controller run against it."""

import os
import random
import subprocess
import sys
import tempfile
import time
from types import SimpleNamespace

import numpy as np
from drake import lcmt_drake_signal
from pydrake.lcm import DrakeLcmParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from canopies_drake.config import REPO_ROOT
from canopies_drake.joint_order import arm_slice
from canopies_drake.robot_config import load_robot_config
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.hardware import make_hardware_interface, make_station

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


def reference_trajectory(duration, omega=OMEGA, settle=0.5, step=0.002):
    """The command applied straight to the simulated station, after the robot has settled at
    home as a long-running bridge has: joint positions every ``step`` from the onset."""
    diagram, _ = make_station(scenario(), load_robot_config())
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


class BridgeProcess:
    """``python -m canopies_drake.station.lcm_bridge`` on a fresh multicast port and channel
    suffix (``params``, Drake's DrakeLcmParams of its bus), always killed on exit; the robot
    of ``scenario`` with the ``overrides`` (noise-free wrist sensors on top)."""

    def __init__(self, scenario: str = "home_pose", overrides=()):
        self.scenario = scenario
        self.overrides = [a for o in overrides for a in ("--set", o)]
        rng = random.Random(os.urandom(8))
        self.params = DrakeLcmParams(
            lcm_url=f"udpm://239.255.76.67:{rng.randint(20000, 60000)}?ttl=0",
            channel_suffix=f"_TEST{os.getpid()}_{rng.randint(0, 10**6)}",
        )
        self.log = tempfile.TemporaryFile(mode="w+")
        self.process = None

    def __enter__(self):
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "canopies_drake.station.lcm_bridge",
                "--scenario",
                self.scenario,
                *self.overrides,
                "--set",
                "station.wrist_ft.force_noise_std=0",
                "--set",
                "station.wrist_ft.torque_noise_std=0",
                "--lcm-url",
                self.params.lcm_url,
                "--channel-suffix",
                self.params.channel_suffix,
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

    def wait_until_steady(self, lcm, channel, timeout=20.0, window=0.5) -> bool:
        """Until the bridge's state stamps have kept pace with the wall clock for ``window``
        seconds (its first moments, imports and first steps, run behind real time): True, or
        False if in ``timeout`` they never did (an overloaded machine)."""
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
                    return True
        assert arrivals, f"no state from the bridge in {timeout} s:\n{self.output()}"
        return False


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
