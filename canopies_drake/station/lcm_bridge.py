"""The robot side of the hardware interface, for simulation: the simulated station over LCM.

    python -m canopies_drake.station.lcm_bridge --scenario home_pose \\
        [--lcm-url 'udpm://239.255.76.67:7667?ttl=0'] [--channel-suffix _ROBOT2] \\
        --realtime 1.0 [--duration SECONDS] [--set key.path=value ...] \\
        [--publish-period 0.01] [--command-timeout 0.1]

builds :func:`canopies_drake.station.sim_station.make_simulated_station` for the scenario,
on the scenario's LCM bus ``lcm_buses.default`` (Drake's ``DrakeLcmParams``; ``--lcm-url`` and
``--channel-suffix`` override its ``lcm_url`` and ``channel_suffix``), feeds it the command
channels of :mod:`canopies_drake.station.hardware` and publishes its joint state, wrist
wrenches and full robot state on the state channels every ``publish_period``, while the
simulator, set up from the scenario's ``simulator`` (Drake's ``SimulatorConfig``), runs at
``realtime`` times wall-clock speed (the flag overrides the config's ``target_realtime_rate``).
A controller diagram built around
:func:`canopies_drake.station.hardware.make_hardware_interface` in another process, on the same
URL and suffix, then drives the simulated robot as it would the real one. Both processes must
run at real-time rate 1.0:
each side's watchdog counts in its own diagram time.

The robot side has its own watchdog, as a real robot's drives do: until the first velocity
command, and whenever no new one has come for ``command_timeout`` seconds, the station gets zero
velocity. Head and tool commands hold their last value (zeros before the first message).

Simulation only: a push on a simulated tool, [f; τ] in W at its TCP as an ``lcmt_force_torque``
on ``SIM_WRENCH_EXTERNAL_W_{LEFT,RIGHT}``, is fed to the station's ``wrench_external_W_{side}``
and held until the next message (the hardware interface never publishes these; on the real
robot a human pushes).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

from drake import lcmt_drake_signal, lcmt_force_torque
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import Multiplexer

from canopies_drake.config import ConfigError, add_overrides_argument
from canopies_drake.joint_order import NUM_COMMANDED, SIDES
from canopies_drake.robot_config import RobotConfig
from canopies_drake.scenarios import Scenario, check_lcm_buses, load_scenario, resolve, twin_bus
from canopies_drake.station.hardware import (
    COMMAND_COORDS,
    JOINT_STATE_COORDS,
    JOINT_STATE_PORTS,
    Channels,
    ForceTorqueToWrench,
    LcmBus,
    SignalToVector,
    VectorToSignal,
    Watchdog,
    WrenchToForceTorque,
    add_lcm_interface,
)
from canopies_drake.station.sim_station import Station, make_simulated_station


def make_lcm_bridge(
    scenario: Scenario,
    robot: RobotConfig,
    *,
    lcm: LcmBus | None = None,
    publish_period: float = 0.01,
    command_timeout: float = 0.1,
) -> tuple[Diagram, Station]:
    """The simulated station wired to LCM: ``lcm`` a bus as the hardware interface takes it
    (:mod:`canopies_drake.station.hardware`), by default the scenario's ``lcm_buses.default``.

    The returned diagram exports one output, ``command_watchdog_tripped`` (1), and the station
    is returned for its handles (plant, robot instance) so a caller can set its initial state.
    """
    channels = Channels()
    builder = DiagramBuilder()
    lcm_system = add_lcm_interface(builder, twin_bus(scenario) if lcm is None else lcm)
    station = make_simulated_station(scenario, robot)
    diagram = builder.AddNamedSystem("station", station.diagram)

    for port, coords in COMMAND_COORDS.items():
        subscriber = builder.AddNamedSystem(
            f"{port}_subscriber",
            LcmSubscriberSystem.Make(channels.command(port), lcmt_drake_signal, lcm_system),
        )
        decoder = builder.AddNamedSystem(
            f"{port}_decoder",
            SignalToVector(len(coords), coords=coords, channel=channels.command(port)),
        )
        builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("message"))
        if port != "joint_velocity_command":
            builder.Connect(decoder.GetOutputPort("value"), diagram.GetInputPort(port))
            continue
        watchdog = builder.AddNamedSystem(
            "command_watchdog",
            Watchdog(NUM_COMMANDED, 1, timeout=command_timeout, period=publish_period),
        )
        builder.Connect(decoder.GetOutputPort("value"), watchdog.GetInputPort("command"))
        builder.Connect(decoder.GetOutputPort("stamp"), watchdog.GetInputPort("heartbeat"))
        builder.Connect(watchdog.GetOutputPort("command"), diagram.GetInputPort(port))
        builder.ExportOutput(watchdog.GetOutputPort("tripped"), "command_watchdog_tripped")

    for side in SIDES:
        subscriber = builder.AddNamedSystem(
            f"sim_wrench_external_W_{side}_subscriber",
            LcmSubscriberSystem.Make(
                channels.sim_wrench_external_W(side), lcmt_force_torque, lcm_system
            ),
        )
        decoder = builder.AddNamedSystem(
            f"sim_wrench_external_W_{side}_decoder", ForceTorqueToWrench()
        )
        builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("message"))
        builder.Connect(
            decoder.GetOutputPort("wrench"), diagram.GetInputPort(f"wrench_external_W_{side}")
        )

    def publish(name: str, channel: str, lcm_type, encoder):
        encoder = builder.AddNamedSystem(f"{name}_encoder", encoder)
        publisher = builder.AddNamedSystem(
            f"{name}_publisher",
            LcmPublisherSystem.Make(channel, lcm_type, lcm_system, publish_period),
        )
        builder.Connect(encoder.get_output_port(), publisher.get_input_port())
        return encoder

    encoder = publish(
        "joint_state", channels.joint_state, lcmt_drake_signal, VectorToSignal(JOINT_STATE_COORDS)
    )
    joint_state = builder.AddNamedSystem(
        "joint_state_mux", Multiplexer(list(JOINT_STATE_PORTS.values()))
    )
    for i, name in enumerate(JOINT_STATE_PORTS):
        builder.Connect(diagram.GetOutputPort(name), joint_state.get_input_port(i))
    builder.Connect(joint_state.get_output_port(), encoder.get_input_port())
    for side in SIDES:
        encoder = publish(
            f"wrench_S_{side}", channels.wrench_S(side), lcmt_force_torque, WrenchToForceTorque()
        )
        builder.Connect(diagram.GetOutputPort(f"wrench_S_{side}"), encoder.get_input_port())
    names = station.plant.GetStateNames(station.robot, add_model_instance_prefix=False)
    encoder = publish("robot_state", channels.robot_state, lcmt_drake_signal, VectorToSignal(names))
    builder.Connect(diagram.GetOutputPort("robot_state"), encoder.get_input_port())

    bridge = builder.Build()
    bridge.set_name("lcm_bridge")
    return bridge, station


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m canopies_drake.station.lcm_bridge", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenario", default="home_pose", help="scenario name or YAML path")
    add_overrides_argument(parser)
    parser.add_argument(
        "--lcm-url", help="the LCM URL (default: the scenario's lcm_buses.default.lcm_url)"
    )
    parser.add_argument(
        "--channel-suffix",
        help="appended to every channel name (default: lcm_buses.default.channel_suffix)",
    )
    parser.add_argument("--realtime", type=float, default=1.0, help="target real-time rate")
    parser.add_argument("--duration", type=float, default=math.inf, help="simulated seconds")
    parser.add_argument("--publish-period", type=float, default=0.01, help="state period [s]")
    parser.add_argument("--command-timeout", type=float, default=0.1, help="watchdog [s]")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario, args.overrides)
        robot, _ = resolve(scenario)
    except ConfigError as e:
        print(f"lcm_bridge: error: {e}", file=sys.stderr)
        return 2
    bus = twin_bus(scenario)
    if args.lcm_url is not None:
        bus.lcm_url = args.lcm_url
    if args.channel_suffix is not None:
        bus.channel_suffix = args.channel_suffix
    try:
        check_lcm_buses(scenario.lcm_buses)
    except ValueError as e:
        print(f"lcm_bridge: error: --lcm-url: {e}", file=sys.stderr)
        return 2
    bridge, _ = make_lcm_bridge(
        scenario, robot, publish_period=args.publish_period, command_timeout=args.command_timeout
    )
    simulator = Simulator(bridge)
    ApplySimulatorConfig(scenario.simulator, simulator)
    simulator.set_target_realtime_rate(args.realtime)
    simulator.Initialize()
    print(
        f"lcm_bridge: {args.scenario} on {bus.lcm_url or 'the default LCM URL'}, channels "
        f"{Channels.prefix}*{bus.channel_suffix}, real-time rate {args.realtime}",
        flush=True,
    )
    start = time.perf_counter()
    try:
        simulator.AdvanceTo(args.duration)
    except KeyboardInterrupt:
        pass
    wall = time.perf_counter() - start
    sim_time = simulator.get_context().get_time()
    print(f"lcm_bridge: simulated {sim_time:.3f} s in {wall:.3f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
