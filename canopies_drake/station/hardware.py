"""The hardware twin of the station: the same ports as the simulated station, served over LCM.

:func:`make_hardware_interface` returns a Diagram with exactly the vector ports of
:func:`canopies_drake.station.sim_station.make_simulated_station` (names and sizes), so a
controller is wired once and runs against the simulator or the robot (RussTedrake/manipulation's
``MakeHardwareStation`` pattern; :func:`make_station` is the one place that decides):

.. code-block:: yaml

    name: hardware_interface
    input_ports:
    - joint_velocity_command     # 18, published on JOINT_VELOCITY_COMMAND (through the watchdog)
    - head_position_command      # 2, published on HEAD_POSITION_COMMAND
    - tool_command_left          # 2, published on TOOL_COMMAND_LEFT
    - tool_command_right         # 2, published on TOOL_COMMAND_RIGHT
    - wrench_external_W_left     # 6, ignored: on hardware the human pushes the real tool
    - wrench_external_W_right    # 6, ignored
    output_ports:
    - joint_position_measured    # 19, from JOINT_STATE
    - joint_velocity_measured    # 19, from JOINT_STATE
    - head_position_measured     # 2, from JOINT_STATE
    - wrench_S_left              # 6, from WRENCH_S_LEFT
    - wrench_S_right             # 6, from WRENCH_S_RIGHT
    - bunch_status               # bunch_status_size zeros: the robot cannot sense this
    - robot_state                # only if robot_state_size is given, from ROBOT_STATE
    - watchdog_tripped           # 1: 1.0 while the velocity command is forced to zero

LCM. The twin takes its bus as Drake's hardware_sim does: a ``DrakeLcmParams`` (``lcm_url``, ""
for LCM's default ``udpm://239.255.76.67:7667?ttl=0`` or ``$LCM_DEFAULT_URL``, and
``channel_suffix``, appended to every channel name by the DrakeLcm itself, so that two robots,
or two tests, share one network apart), the scenario's bus :data:`TWIN_BUS` of
``lcm_buses`` by default; or an ``LcmBuses`` (``ApplyLcmBusConfig``), whose bus
:data:`TWIN_BUS` it uses; or any ``DrakeLcmInterface`` (a ``memq://`` DrakeLcm shared with a
fake robot in a test).

Channels and messages (every channel name is ``CANOPIES_`` + the name below, then the bus's
``channel_suffix``; the vector layouts are those of :mod:`canopies_drake.joint_order`):

========================= ================== ====== =============================================
channel                   type               from   contents
========================= ================== ====== =============================================
JOINT_VELOCITY_COMMAND    lcmt_drake_signal  ctrl   18 values, coord = COMMANDED_VELOCITIES
HEAD_POSITION_COMMAND     lcmt_drake_signal  ctrl   2 values, coord = HEAD_JOINTS [rad]
TOOL_COMMAND_{LEFT,RIGHT} lcmt_drake_signal  ctrl   2 values, coord = {side}_gripper, {side}_cutter
JOINT_STATE               lcmt_drake_signal  robot  40 values, coord = position/<joint> for the 19
                                                    measured joints, velocity/<joint> for the same
                                                    19, then position/head_pan, position/head_tilt
WRENCH_S_{LEFT,RIGHT}     lcmt_force_torque  robot  raw wrist F/T [N, N·m] in the sensor frame S,
                                                    the wrench the tool exerts on the wrist (see
                                                    canopies_drake.station.wrist_ft)
ROBOT_STATE               lcmt_drake_signal  robot  optional: the full [q; v] of the robot model,
                                                    coord = the plant's state names
========================= ================== ====== =============================================

Every message carries its sender's clock in microseconds (``lcmt_drake_signal.timestamp``,
``lcmt_force_torque.timestamp``): the controller diagram's time on commands, the robot's clock on
state. The two clocks are never compared. Values are SI (m, rad, m/s, rad/s, N, N·m); tool
commands are closures in [0, 1], 0 open. A receiver checks ``coord`` against the layout it
expects and raises on a mismatch, so a robot and a controller that disagree about the joint
order fail at the first message instead of moving the wrong joint.

Watchdog. A message is *new* when its timestamp differs from the previous one on that channel;
the watchdog notes the interface diagram's time at which it sees each new JOINT_STATE,
WRENCH_S_LEFT and WRENCH_S_RIGHT message and trips when, for any of them, more than
``watchdog_timeout`` seconds of diagram time have passed without one (a dead F/T link must stop
an admittance controller as surely as a dead joint link). It is also tripped until the first
JOINT_STATE message arrives, since before that the measured positions are zeros, not the robot.
While tripped it publishes zero velocity commands instead of the controller's (head and tool
position commands pass through: they hold, rather than move, the robot) and outputs
``watchdog_tripped`` = 1; it recovers by itself when messages flow again. Only the arrival time in
the interface's own clock is used, because the robot's timestamps are on another clock (the
bridge's simulation time, or the robot's computer) with an unknown offset, and a timestamp
comparison would need clock synchronisation. Diagram time is the right clock in both uses: on
hardware the diagram runs at real-time rate 1.0, so it is wall-clock time; in tests it is the
simulated time the fake robot publishes against, so the watchdog stays deterministic there. The
check runs every ``publish_period``, so the first zero command goes out between
``watchdog_timeout`` and ``watchdog_timeout + 2 publish_period`` after the last message was
polled (measured: 120 ms after killing the robot process, with the defaults).

Timing. Messages enter the diagram only when the simulator steps (the LcmInterfaceSystem polls
then), so a state message waits up to one controller step; a discrete controller at time t sees
every message polled by t, a publish-event logger at t the ones polled by t − period. A DrakeLcm
subscription holds one message between polls and keeps the newest, so the interface always
sees the latest state but a channel faster than the controller drops messages. When waiting for
the first state (``wait_for_state_timeout``), call ``simulator.ResetStatistics()`` after
``Initialize()``, or the real-time pacing counts the wait and then runs that long flat out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from drake import lcmt_drake_signal, lcmt_force_torque
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm, DrakeLcmInterface, DrakeLcmParams
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.lcm import (
    LcmBuses,
    LcmInterfaceSystem,
    LcmPublisherSystem,
    LcmSubscriberSystem,
)
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, Multiplexer

from canopies_drake.joint_order import (
    COMMANDED_VELOCITIES,
    HEAD_JOINTS,
    MEASURED_JOINTS,
    NUM_COMMANDED,
    NUM_MEASURED,
    SIDES,
)
from canopies_drake.robot_model import robot_model
from canopies_drake.scenarios import TWIN_BUS, twin_bus

#: The robot's channel names start with this (the bus's ``channel_suffix`` tells robots apart).
CHANNEL_PREFIX = "CANOPIES_"

#: Names of the entries of each command message, in order.
COMMAND_COORDS = {
    "joint_velocity_command": tuple(COMMANDED_VELOCITIES),
    "head_position_command": tuple(HEAD_JOINTS),
    **{f"tool_command_{s}": (f"{s}_gripper", f"{s}_cutter") for s in SIDES},
}
#: Names of the entries of a JOINT_STATE message, in order.
JOINT_STATE_COORDS = (
    tuple(f"position/{n}" for n in MEASURED_JOINTS)
    + tuple(f"velocity/{n}" for n in MEASURED_JOINTS)
    + tuple(f"position/{n}" for n in HEAD_JOINTS)
)
#: How JOINT_STATE splits into the station's output ports.
JOINT_STATE_PORTS = {
    "joint_position_measured": NUM_MEASURED,
    "joint_velocity_measured": NUM_MEASURED,
    "head_position_measured": len(HEAD_JOINTS),
}
WRENCH_FIELDS = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class Channels:
    """The LCM channel names of the robot, as the twin's two sides publish and subscribe them
    (the DrakeLcm appends its ``channel_suffix`` on the wire)."""

    prefix = CHANNEL_PREFIX  # not a field: the suffix, not the name, tells robots apart

    def command(self, port: str) -> str:
        """The channel of a command input port (``joint_velocity_command``, ...)."""
        return self.prefix + port.upper()

    @property
    def joint_state(self) -> str:
        return self.prefix + "JOINT_STATE"

    def wrench_S(self, side: str) -> str:
        return self.prefix + f"WRENCH_S_{side.upper()}"

    @property
    def robot_state(self) -> str:
        return self.prefix + "ROBOT_STATE"

    def sim_wrench_external_W(self, side: str) -> str:
        """Simulation only: a push on the simulated tool ([f; τ] in W at the TCP), which the
        LCM bridge feeds to the station's ``wrench_external_W_{side}``."""
        return self.prefix + f"SIM_WRENCH_EXTERNAL_W_{side.upper()}"


def to_utime(time: float) -> int:
    return int(round(time * 1e6))


class VectorToSignal(LeafSystem):
    """Encodes a vector input as an ``lcmt_drake_signal`` stamped with the diagram time [µs].

    .. code-block:: yaml

        name: vector_to_signal
        input_ports:
        - value
        output_ports:
        - message
    """

    def __init__(self, coords: Sequence[str]):
        super().__init__()
        self._coords = list(coords)
        self._value = self.DeclareVectorInputPort("value", len(self._coords))
        self.DeclareAbstractOutputPort(
            "message", lambda: AbstractValue.Make(lcmt_drake_signal()), self._calc
        )

    def _calc(self, context, output) -> None:
        msg = lcmt_drake_signal()
        msg.dim = len(self._coords)
        msg.val = self._value.Eval(context).tolist()
        msg.coord = self._coords
        msg.timestamp = to_utime(context.get_time())
        output.set_value(msg)


class SignalToVector(LeafSystem):
    """Decodes an ``lcmt_drake_signal`` into a vector, checking its layout.

    .. code-block:: yaml

        name: signal_to_vector
        input_ports:
        - message
        output_ports:
        - value
        - stamp

    ``value`` is ``default`` until a message has arrived (an empty message is the subscriber's
    placeholder). ``stamp`` is the message's timestamp [s], NaN until a message has arrived.
    With ``coords`` the message's coord names must match exactly; without, only its size is
    checked. A mismatch raises ValueError naming ``channel``.
    """

    def __init__(
        self,
        size: int,
        *,
        coords: Sequence[str] | None = None,
        channel: str = "",
        default: np.ndarray | None = None,
    ):
        super().__init__()
        if coords is not None and len(coords) != size:
            raise ValueError(f"{channel}: {len(coords)} coord names for a vector of {size}")
        self._size = size
        self._coords = None if coords is None else list(coords)
        self._channel = channel
        self._default = np.zeros(size) if default is None else np.asarray(default, float)
        self._message = self.DeclareAbstractInputPort(
            "message", AbstractValue.Make(lcmt_drake_signal())
        )
        self.DeclareVectorOutputPort("value", size, self._calc_value)
        self.DeclareVectorOutputPort("stamp", 1, self._calc_stamp)

    def _checked(self, context):
        msg = self._message.Eval(context)
        if msg.dim == 0:
            return None
        if self._coords is not None and msg.coord != self._coords:
            raise ValueError(
                f"{self._channel}: expected coord {self._coords}, got {msg.coord} "
                "(robot and controller disagree about the joint order)"
            )
        if msg.dim != self._size:
            raise ValueError(f"{self._channel}: expected {self._size} values, got {msg.dim}")
        return msg

    def _calc_value(self, context, output) -> None:
        msg = self._checked(context)
        output.SetFromVector(self._default if msg is None else msg.val)

    def _calc_stamp(self, context, output) -> None:
        msg = self._message.Eval(context)
        output.SetAtIndex(0, np.nan if msg.dim == 0 else msg.timestamp * 1e-6)


class WrenchToForceTorque(LeafSystem):
    """Encodes a wrench [f; τ] as an ``lcmt_force_torque`` stamped with the diagram time [µs].

    .. code-block:: yaml

        name: wrench_to_force_torque
        input_ports:
        - wrench
        output_ports:
        - message
    """

    def __init__(self):
        super().__init__()
        self._wrench = self.DeclareVectorInputPort("wrench", 6)
        self.DeclareAbstractOutputPort(
            "message", lambda: AbstractValue.Make(lcmt_force_torque()), self._calc
        )

    def _calc(self, context, output) -> None:
        msg = lcmt_force_torque()
        msg.timestamp = to_utime(context.get_time())
        for name, value in zip(WRENCH_FIELDS, self._wrench.Eval(context), strict=True):
            setattr(msg, name, float(value))
        output.set_value(msg)


class ForceTorqueToWrench(LeafSystem):
    """Decodes an ``lcmt_force_torque`` into a wrench [f; τ] and its timestamp [s].

    .. code-block:: yaml

        name: force_torque_to_wrench
        input_ports:
        - message
        output_ports:
        - wrench
        - stamp

    Before any message the subscriber holds a zero message stamped 0, which is indistinguishable
    from a real one; the watchdog's start-up grace covers that.
    """

    def __init__(self):
        super().__init__()
        self._message = self.DeclareAbstractInputPort(
            "message", AbstractValue.Make(lcmt_force_torque())
        )
        self.DeclareVectorOutputPort("wrench", 6, self._calc_wrench)
        self.DeclareVectorOutputPort("stamp", 1, self._calc_stamp)

    def _calc_wrench(self, context, output) -> None:
        msg = self._message.Eval(context)
        output.SetFromVector([getattr(msg, name) for name in WRENCH_FIELDS])

    def _calc_stamp(self, context, output) -> None:
        output.SetAtIndex(0, self._message.Eval(context).timestamp * 1e-6)


class Watchdog(LeafSystem):
    """Passes ``command`` through while every heartbeat is fresh, zeros otherwise.

    .. code-block:: yaml

        name: watchdog
        input_ports:
        - command
        - heartbeat
        output_ports:
        - command
        - tripped

    ``heartbeat`` holds one message timestamp per watched channel (NaN: nothing received yet).
    Every ``period`` the watchdog records the diagram time at which each heartbeat last changed;
    it trips while any heartbeat is NaN or unchanged for more than ``timeout`` seconds. At
    initialization every non-NaN heartbeat counts as just received (a start-up grace of
    ``timeout``).
    """

    def __init__(self, command_size: int, num_heartbeats: int, *, timeout: float, period: float):
        super().__init__()
        if not timeout > 0 or not period > 0:
            raise ValueError(f"watchdog: expected timeout, period > 0 s, got {timeout}, {period}")
        self._n = num_heartbeats
        self._timeout = timeout
        self._command = self.DeclareVectorInputPort("command", command_size)
        self._heartbeat = self.DeclareVectorInputPort("heartbeat", num_heartbeats)
        # [last stamp per heartbeat; diagram time it was first seen; tripped]
        initial = np.concatenate([np.full(num_heartbeats, np.nan), np.zeros(num_heartbeats), [1]])
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "command",
            command_size,
            self._calc_command,
            {
                self.discrete_state_ticket(self._state),
                self.input_port_ticket(self._command.get_index()),
            },
        )
        self.DeclareVectorOutputPort(
            "tripped", 1, self._calc_tripped, {self.discrete_state_ticket(self._state)}
        )

    def _write(self, state, stamps, seen, time) -> None:
        tripped = bool(np.isnan(stamps).any() or (time - seen > self._timeout).any())
        state.set_value(np.concatenate([stamps, seen, [float(tripped)]]))

    def _initialize(self, context, discrete_state) -> None:
        time = context.get_time()
        self._write(
            discrete_state.get_mutable_vector(),
            self._heartbeat.Eval(context).copy(),
            np.full(self._n, time),
            time,
        )

    def _update(self, context, discrete_state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        stamps, seen = x[: self._n].copy(), x[self._n : 2 * self._n].copy()
        heartbeat = self._heartbeat.Eval(context)
        new = ~np.isnan(heartbeat) & (np.isnan(stamps) | (heartbeat != stamps))
        time = context.get_time()
        stamps[new] = heartbeat[new]
        seen[new] = time
        self._write(discrete_state.get_mutable_vector(), stamps, seen, time)

    def _calc_command(self, context, output) -> None:
        if self._tripped(context):
            output.SetFromVector(np.zeros(output.size()))
        else:
            output.SetFromVector(self._command.Eval(context))

    def _calc_tripped(self, context, output) -> None:
        output.SetAtIndex(0, float(self._tripped(context)))

    def _tripped(self, context) -> bool:
        return context.get_discrete_state(self._state).get_value()[-1] > 0.5


LcmBus = DrakeLcmParams | LcmBuses | DrakeLcmInterface


def add_lcm_interface(builder: DiagramBuilder, lcm: LcmBus) -> DrakeLcmInterface:
    """The LCM that the twin's subscribers and publishers in ``builder`` use (module
    docstring): for ``DrakeLcmParams`` a new DrakeLcm, for any DrakeLcmInterface that one, each
    pumped each step by an LcmInterfaceSystem ("lcm") added to ``builder``; for ``LcmBuses`` its
    bus :data:`TWIN_BUS`, an LcmInterfaceSystem already in the outer diagram."""
    if isinstance(lcm, LcmBuses):
        return lcm.Find("the hardware twin", TWIN_BUS)
    if isinstance(lcm, LcmInterfaceSystem):
        return lcm
    if isinstance(lcm, DrakeLcmParams):
        lcm = DrakeLcm(lcm)
    if not isinstance(lcm, DrakeLcmInterface):
        raise TypeError(
            f"lcm: expected DrakeLcmParams, LcmBuses or a DrakeLcmInterface, got {lcm!r}"
        )
    return builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))


def make_hardware_interface(
    lcm: LcmBus | None = None,
    *,
    bunch_status_size: int = 0,
    robot_state_size: int | None = None,
    publish_period: float = 0.01,
    watchdog_timeout: float = 0.1,
    wait_for_state_timeout: float = 0.0,
) -> Diagram:
    """The robot over LCM, with the simulated station's vector ports (see the module docstring).

    Args:
        lcm: the bus (module docstring): ``DrakeLcmParams`` (default: ``DrakeLcmParams()``,
            LCM's default URL, no suffix), ``LcmBuses`` or a DrakeLcmInterface.
        bunch_status_size: size of the ``bunch_status`` output, 2 per bunch of the scenario
            (zeros: the robot does not sense whether a bunch is on the vine or held).
        robot_state_size: if given, also output ``robot_state`` of this size from ROBOT_STATE.
        publish_period: period [s] of the command messages and of the watchdog's check; the
            controller's period.
        watchdog_timeout: seconds of diagram time without a new state or wrench message after
            which the velocity command is forced to zero.
        wait_for_state_timeout: if > 0, Simulator.Initialize waits up to this many wall-clock
            seconds for the first JOINT_STATE message (and raises RuntimeError if none comes),
            so the controller starts on the robot's real pose instead of zeros.
    """
    channels = Channels()
    builder = DiagramBuilder()
    lcm_system = add_lcm_interface(builder, DrakeLcmParams() if lcm is None else lcm)

    watchdog = builder.AddNamedSystem(
        "watchdog",
        Watchdog(NUM_COMMANDED, 3, timeout=watchdog_timeout, period=publish_period),
    )
    builder.ExportInput(watchdog.GetInputPort("command"), "joint_velocity_command")
    for port, coords in COMMAND_COORDS.items():
        encoder = builder.AddNamedSystem(f"{port}_encoder", VectorToSignal(coords))
        publisher = builder.AddNamedSystem(
            f"{port}_publisher",
            LcmPublisherSystem.Make(
                channels.command(port), lcmt_drake_signal, lcm_system, publish_period
            ),
        )
        builder.Connect(encoder.get_output_port(), publisher.get_input_port())
        if port == "joint_velocity_command":
            builder.Connect(watchdog.GetOutputPort("command"), encoder.get_input_port())
        else:
            builder.ExportInput(encoder.get_input_port(), port)
    for side in SIDES:
        # Declared so the wiring matches the simulation; nothing reads them on hardware.
        sink = builder.AddNamedSystem(f"wrench_external_W_{side}_ignored", _Sink(6))
        builder.ExportInput(sink.get_input_port(), f"wrench_external_W_{side}")

    heartbeats = builder.AddNamedSystem("heartbeats", Multiplexer([1, 1, 1]))
    builder.Connect(heartbeats.get_output_port(), watchdog.GetInputPort("heartbeat"))

    state_subscriber = builder.AddNamedSystem(
        "joint_state_subscriber",
        LcmSubscriberSystem.Make(
            channels.joint_state,
            lcmt_drake_signal,
            lcm_system,
            wait_for_message_on_initialization_timeout=wait_for_state_timeout,
        ),
    )
    state_decoder = builder.AddNamedSystem(
        "joint_state_decoder",
        SignalToVector(
            len(JOINT_STATE_COORDS), coords=JOINT_STATE_COORDS, channel=channels.joint_state
        ),
    )
    builder.Connect(state_subscriber.get_output_port(), state_decoder.GetInputPort("message"))
    builder.Connect(state_decoder.GetOutputPort("stamp"), heartbeats.get_input_port(0))
    split = builder.AddNamedSystem(
        "joint_state_split", Demultiplexer(list(JOINT_STATE_PORTS.values()))
    )
    builder.Connect(state_decoder.GetOutputPort("value"), split.get_input_port())
    for i, name in enumerate(JOINT_STATE_PORTS):
        builder.ExportOutput(split.get_output_port(i), name)

    for i, side in enumerate(SIDES):
        subscriber = builder.AddNamedSystem(
            f"wrench_S_{side}_subscriber",
            LcmSubscriberSystem.Make(channels.wrench_S(side), lcmt_force_torque, lcm_system),
        )
        decoder = builder.AddNamedSystem(f"wrench_S_{side}_decoder", ForceTorqueToWrench())
        builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("message"))
        builder.Connect(decoder.GetOutputPort("stamp"), heartbeats.get_input_port(1 + i))
        builder.ExportOutput(decoder.GetOutputPort("wrench"), f"wrench_S_{side}")

    bunch_status = builder.AddNamedSystem(
        "bunch_status_unknown", ConstantVectorSource(np.zeros(bunch_status_size))
    )
    builder.ExportOutput(bunch_status.get_output_port(), "bunch_status")

    if robot_state_size is not None:
        subscriber = builder.AddNamedSystem(
            "robot_state_subscriber",
            LcmSubscriberSystem.Make(channels.robot_state, lcmt_drake_signal, lcm_system),
        )
        decoder = builder.AddNamedSystem(
            "robot_state_decoder", SignalToVector(robot_state_size, channel=channels.robot_state)
        )
        builder.Connect(subscriber.get_output_port(), decoder.GetInputPort("message"))
        builder.ExportOutput(decoder.GetOutputPort("value"), "robot_state")

    builder.ExportOutput(watchdog.GetOutputPort("tripped"), "watchdog_tripped")
    diagram = builder.Build()
    diagram.set_name("hardware_interface")
    return diagram


class _Sink(LeafSystem):
    """An input port that nothing reads."""

    def __init__(self, size: int):
        super().__init__()
        self.DeclareVectorInputPort("u", size)


def make_station(
    scenario,
    robot,
    *,
    hardware: bool = False,
    lcm: LcmBus | None = None,
    **interface_options,
):
    """The one place that decides simulation or hardware. Returns (diagram, station): the
    simulated station's diagram and its :class:`~canopies_drake.station.sim_station.Station`
    (the plant's handles), or with ``hardware`` the LCM interface to the robot with the same
    ports (``bunch_status`` sized from the scenario's bunches, ``robot_state`` from the robot
    model) on ``lcm``, by default the scenario's bus :data:`TWIN_BUS`, and None.
    ``interface_options`` go to :func:`make_hardware_interface` (hardware only).
    """
    from canopies_drake.station.sim_station import make_simulated_station

    if not hardware:
        if interface_options or lcm is not None:
            raise TypeError("make_station: LCM and interface options are for hardware=True")
        station = make_simulated_station(scenario, robot)
        return station.diagram, station
    model = robot_model(robot)
    interface_options.setdefault("bunch_status_size", 2 * len(scenario.vineyard.layout()))
    interface_options.setdefault(
        "robot_state_size", model.plant.num_multibody_states(model.instance)
    )
    interface = make_hardware_interface(
        twin_bus(scenario) if lcm is None else lcm, **interface_options
    )
    return interface, None
