"""The wrist F/T pre-processing of Section 6.1.2 as a Drake system, thin over
:mod:`canopies_drake.ft_filter`, plus the routines that identify the payload and calibrate the
contact detector on the simulated station.

Per tick: raw reading → payload compensation (identified payload plus any grasped point mass)
→ first-order low-pass → contact detector → h_ext = [f; τ] in W about the TCP, zero outside
contact. h_ext is the wrench applied TO the tool by the environment or the operator (see
:mod:`canopies_drake.ft_filter` for the frames and signs).

Grasped payloads. The FSM knows when a bunch is grasped (and cut) and released, and tells the
filter through ``payload_mass_added`` = [m, p_T] (kg; m, in the TCP frame T):

* m = 0: nothing held beyond the identified payload (also when the port is not connected);
* m > 0: a point mass m at p_T is added to the payload model;
* m = NaN: something of unknown mass is held near p_T (a cut bunch, the arm holding still).
  The filter weighs it over ``config.added_mass_window`` from the first tick it sees NaN (no
  contact is reported meanwhile), fits its point's component across gravity from the torque,
  and compensates with that until the port changes; sending 0 (release) forgets it, a later
  NaN weighs again.

Whenever the payload model changes, the low-pass restarts at the newly compensated reading, so
the model switch itself does not look like a contact. For ``config.warmup_time`` after
initialization no contact is reported, while the sensor and the low-pass settle.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from canopies_drake.ft_filter import (
    GRAVITY_W,
    ContactDetector,
    ContactThresholds,
    FTFilterConfig,
    LowPassFilter,
    PayloadEstimate,
    add_point_mass,
    calibrate_contact_thresholds,
    external_wrench_W,
    fit_point_from_torque,
    identify_payload,
)
from canopies_drake.joint_order import MEASURED_JOINTS, NUM_MEASURED, SIDES, arm_slice
from canopies_drake.scenarios import RobotConfig, Scenario
from canopies_drake.station.servos import robot_index_map
from canopies_drake.station.sim_station import make_parser, make_simulated_station

__all__ = [
    "DEFAULT_WRIST_POSES",
    "WristFTFilter",
    "WristKinematics",
    "calibrate_contact_detector",
    "identify_payload_in_simulation",
]

# Payload state: mode, weighed mass and point (S), samples so far, Σ g_S, Σ τ residual,
# Σ g·f residual, Σ |g|², then the extra point mass [m, p_S] applied at the last tick.
_NONE, _WEIGHING, _WEIGHED = 0.0, 1.0, 2.0
_PAYLOAD_STATE = 18


class WristKinematics:
    """R_WS, p_WS and p_WT of one wrist (S = ``{side}_tool_link``, T = ``{side}_tcp``) from the
    19 measured joint positions, on a MultibodyPlant of the robot alone."""

    def __init__(self, robot: RobotConfig, side: str):
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        plant = MultibodyPlant(0.0)
        (instance,) = make_parser(plant).AddModels(url=robot.model_url)
        plant.Finalize()
        self._plant, self._instance = plant, instance
        self._context = plant.CreateDefaultContext()
        self._iq, _ = robot_index_map(plant, instance, MEASURED_JOINTS)
        self._S = plant.GetFrameByName(f"{side}_tool_link", instance)
        X_ST = plant.GetFrameByName(f"{side}_tcp", instance).CalcPose(self._context, self._S)
        self.R_ST, self.p_ST = X_ST.rotation().matrix(), X_ST.translation()

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_WS, p_WS, p_WT) at measured joint positions ``q`` (19)."""
        plant, context = self._plant, self._context
        q_robot = plant.GetPositions(context, self._instance)
        q_robot[self._iq] = q
        plant.SetPositions(context, self._instance, q_robot)
        X_WS = self._S.CalcPoseInWorld(context)
        R_WS, p_WS = X_WS.rotation().matrix(), X_WS.translation()
        return R_WS, p_WS, p_WS + R_WS @ self.p_ST


class WristFTFilter(LeafSystem):
    """Payload compensation, low-pass and contact detection for one wrist F/T sensor.

    .. code-block:: yaml

        name: wrist_ft_filter_{side}
        input_ports:
        - wrench_S                 # 6: raw [f; τ] from the station's wrench_S_{side}
        - joint_position_measured  # 19: measured layout
        - payload_mass_added       # 4: [m, p_T]; 0 none, > 0 known, NaN weigh it (optional)
        output_ports:
        - wrench_W_external        # 6: h_ext [f; τ] on the tool, in W about the TCP (0: no contact)
        - contact                  # 1: 1 in contact, else 0
        - wrench_S_compensated     # 6: filtered compensated [f; τ] in S about S (before gating)

    ``payload`` is the identified payload (:func:`identify_payload_in_simulation` or
    :func:`canopies_drake.ft_filter.identify_payload`), ``thresholds`` the detector's
    calibration (:func:`calibrate_contact_detector`). Updates every ``period`` seconds; the
    outputs are the last update's (no direct feedthrough). All filter, detector and weighing
    state lives in the context's discrete state.
    """

    def __init__(
        self,
        robot: RobotConfig,
        side: str,
        payload: PayloadEstimate,
        thresholds: ContactThresholds,
        config: FTFilterConfig | None = None,
        period: float = 0.002,
    ):
        super().__init__()
        config = config or FTFilterConfig()
        config.validate()
        self.set_name(f"wrist_ft_filter_{side}")
        self._kinematics = WristKinematics(robot, side)
        self._payload = payload
        self._thresholds = thresholds
        self._lowpass = LowPassFilter(config.cutoff_hz, period)
        self._detector = ContactDetector(thresholds, config, period)
        self._weigh_samples = max(1, round(config.added_mass_window / period))
        self._warmup_samples = round(config.warmup_time / period)
        self._wrench = self.DeclareVectorInputPort("wrench_S", 6)
        self._q = self.DeclareVectorInputPort("joint_position_measured", NUM_MEASURED)
        self._added = self.DeclareVectorInputPort("payload_mass_added", 4)
        self._lpf_state = self.DeclareDiscreteState(12)
        self._detector_state = self.DeclareDiscreteState(2)
        self._payload_state = self.DeclareDiscreteState(_PAYLOAD_STATE)
        # Updates left before detecting; also the default, for contexts never initialized.
        self._warmup = self.DeclareDiscreteState(BasicVector([float(self._warmup_samples)]))
        self._out = self.DeclareDiscreteState(13)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._out)}
        for name, rows in (
            ("wrench_W_external", slice(0, 6)),
            ("contact", slice(6, 7)),
            ("wrench_S_compensated", slice(7, 13)),
        ):
            self.DeclareVectorOutputPort(
                name,
                rows.stop - rows.start,
                lambda context, out, rows=rows: out.SetFromVector(
                    context.get_discrete_state(self._out).value()[rows]
                ),
                ticket,
            )

    def added_payload(self, context) -> tuple[float, np.ndarray]:
        """The extra point mass (kg) and its position in S (m) applied at the last update: from
        ``payload_mass_added`` or, after weighing, the weighed one (0 and zeros if none)."""
        state = context.get_discrete_state(self._payload_state).value()
        return float(state[14]), state[15:18].copy()

    def _port_payload(self, context) -> tuple[float, np.ndarray]:
        if not self._added.HasValue(context):
            return 0.0, np.zeros(3)
        value = self._added.Eval(context)
        k = self._kinematics
        return float(value[0]), k.p_ST + k.R_ST @ value[1:]

    def _initialize(self, context, discrete_state):
        R_WS, _, _ = self._kinematics.poses(self._q.Eval(context))
        mass, p_S = self._port_payload(context)
        payload = self._payload
        if not np.isnan(mass) and mass != 0:  # NaN: weighed later, from the identified payload
            payload = add_point_mass(payload, mass, p_S)
            state = discrete_state.get_mutable_vector(self._payload_state).get_mutable_value()
            state[14], state[15:18] = mass, p_S
        compensated = payload.compensate(R_WS, self._wrench.Eval(context))
        discrete_state.get_mutable_vector(self._lpf_state).SetFromVector(
            np.concatenate((compensated, compensated))
        )
        discrete_state.get_mutable_vector(self._warmup).SetAtIndex(0, self._warmup_samples)
        out = np.zeros(13)
        out[7:] = compensated
        discrete_state.get_mutable_vector(self._out).SetFromVector(out)

    def _update(self, context, discrete_state):
        wrench = self._wrench.Eval(context)
        R_WS, p_WS, p_WT = self._kinematics.poses(self._q.Eval(context))
        state = discrete_state.get_mutable_vector(self._payload_state).get_mutable_value()
        mass, p_S = self._port_payload(context)
        weighing = False
        if np.isnan(mass):
            if state[0] == _NONE:
                state[:14] = 0.0
                state[0] = _WEIGHING
            if state[0] == _WEIGHING:
                weighing = True
                self._accumulate(state, R_WS, wrench)
                if state[5] >= self._weigh_samples:
                    n = state[5]
                    weighed = state[12] / state[13]
                    state[1] = weighed
                    state[2:5] = fit_point_from_torque(
                        weighed * state[6:9] / n, state[9:12] / n, p_S
                    )
                    state[0] = _WEIGHED
            extra = (state[1], state[2:5].copy()) if state[0] == _WEIGHED else (0.0, np.zeros(3))
        else:
            state[0] = _NONE
            extra = (mass, p_S) if mass != 0 else (0.0, np.zeros(3))
        payload = add_point_mass(self._payload, *extra) if extra[0] != 0 else self._payload
        compensated = payload.compensate(R_WS, wrench)

        lpf = context.get_discrete_state(self._lpf_state).value()
        applied = np.concatenate(([extra[0]], extra[1]))
        if not np.array_equal(applied, state[14:18]):
            lpf = np.concatenate((compensated, compensated))
        state[14:18] = applied
        lpf, filtered = self._lowpass.step_state(lpf, compensated)
        discrete_state.get_mutable_vector(self._lpf_state).SetFromVector(lpf)

        warmup = discrete_state.get_mutable_vector(self._warmup)
        if warmup.GetAtIndex(0) > 0:
            warmup.SetAtIndex(0, warmup.GetAtIndex(0) - 1)
        if weighing or warmup.GetAtIndex(0) > 0:
            detector, contact = np.zeros(2), False
        else:
            detector, contact = self._detector.step_state(
                context.get_discrete_state(self._detector_state).value(), filtered
            )
        discrete_state.get_mutable_vector(self._detector_state).SetFromVector(detector)
        h = np.zeros(6)
        if contact:
            h = external_wrench_W(R_WS, p_WS, p_WT, filtered - self._thresholds.mean)
        out = np.concatenate((h, [float(contact)], filtered))
        discrete_state.get_mutable_vector(self._out).SetFromVector(out)

    def _accumulate(self, state, R_WS, wrench) -> None:
        g = R_WS.T @ GRAVITY_W
        residual = self._payload.compensate(R_WS, wrench)
        state[5] += 1
        state[6:9] += g
        state[9:12] += residual[3:]
        state[12] += g @ residual[:3]
        state[13] += g @ g


# --- routines on the simulated station --------------------------------------------------------

#: Wrist joint offsets (Δq5, Δq6, Δq7) [rad] from the start pose, visited in this order: from
#: home they turn gravity through all three directions of S (smallest singular value of the
#: stacked regressor ≈ 1.5), with little travel.
DEFAULT_WRIST_POSES = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 1.2),
    (1.0, 0.0, 1.2),
    (1.0, -1.0, 0.0),
    (0.0, -1.0, -1.0),
)


class _StationRun:
    """The simulated station in a diagram with every input exported (and fixed to zero), the
    raw wrench and joint positions logged, and optionally one wrist filter wired in."""

    def __init__(self, scenario, robot, side, q0=None, make_filter=None, period=0.002):
        builder = DiagramBuilder()
        self.station = make_simulated_station(scenario, robot)
        station = builder.AddSystem(self.station.diagram)
        for i in range(station.num_input_ports()):
            port = station.get_input_port(i)
            builder.ExportInput(port, port.get_name())
        q_port = station.GetOutputPort("joint_position_measured")
        wrench_port = station.GetOutputPort(f"wrench_S_{side}")
        self.loggers = {
            "q": LogVectorOutput(q_port, builder, period),
            "wrench": LogVectorOutput(wrench_port, builder, period),
        }
        if make_filter is not None:
            ft = builder.AddSystem(make_filter())
            builder.Connect(wrench_port, ft.GetInputPort("wrench_S"))
            builder.Connect(q_port, ft.GetInputPort("joint_position_measured"))
            builder.ExportInput(ft.GetInputPort("payload_mass_added"), "payload_mass_added")
            for name in ("wrench_W_external", "contact", "wrench_S_compensated"):
                self.loggers[name] = LogVectorOutput(ft.GetOutputPort(name), builder, period)
                builder.ExportOutput(ft.GetOutputPort(name), name)
        builder.ExportOutput(q_port, "joint_position_measured")
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.inputs = {}
        for i in range(self.diagram.num_input_ports()):
            port = self.diagram.get_input_port(i)
            self.inputs[port.get_name()] = port.FixValue(self.context, np.zeros(port.size()))
        if q0 is not None:
            self.station.set_robot_positions(self.context, q0)
        self.simulator = Simulator(self.diagram, self.context)
        self.simulator.Initialize()

    def set(self, name, value) -> None:
        self.inputs[name].GetMutableData().set_value(np.asarray(value, float))

    def advance(self, dt: float) -> None:
        self.simulator.AdvanceTo(self.context.get_time() + dt)

    def out(self, name) -> np.ndarray:
        return self.diagram.GetOutputPort(name).Eval(self.context).copy()

    def log(self, name, since: float) -> np.ndarray:
        """Samples (n x size) of logged signal ``name`` from time ``since`` on."""
        log = self.loggers[name].FindLog(self.context)
        keep = log.sample_times() >= since - 1e-9
        return log.data()[:, keep].T


def identify_payload_in_simulation(
    scenario: Scenario,
    robot: RobotConfig,
    side: str,
    poses=DEFAULT_WRIST_POSES,
    *,
    q0=None,
    speed: float = 1.8,
    settle_time: float = 0.3,
    average_time: float = 0.1,
) -> PayloadEstimate:
    """Identifies ``side``'s payload on the simulated station.

    From ``q0`` (measured layout; the scenario's home by default) the wrist joints 5–7 of that
    arm visit each offset of ``poses`` (rad) by a constant joint-velocity command (at most
    ``speed`` rad/s), then hold still for ``settle_time``; the raw wrench averaged over the next
    ``average_time`` and the orientation there are one sample of :func:`identify_payload`.
    """
    run = _StationRun(scenario, robot, side, q0)
    kinematics = WristKinematics(robot, side)
    commanded = arm_slice(side, "commanded")
    measured = arm_slice(side, "measured")
    wrist_cmd = np.arange(commanded.start + 4, commanded.stop)
    wrist_q = np.arange(measured.start + 4, measured.stop)
    start = run.out("joint_position_measured")[wrist_q]
    rotations, wrenches = [], []
    for offset in poses:
        delta = start + np.asarray(offset, float) - run.out("joint_position_measured")[wrist_q]
        move_time = max(0.1, float(np.max(np.abs(delta))) / speed)
        command = np.zeros(18)
        command[wrist_cmd] = delta / move_time
        run.set("joint_velocity_command", command)
        run.advance(move_time)
        run.set("joint_velocity_command", np.zeros(18))
        run.advance(settle_time)
        since = run.context.get_time()
        run.advance(average_time)
        q = run.log("q", since).mean(axis=0)
        rotations.append(kinematics.poses(q)[0])
        wrenches.append(run.log("wrench", since).mean(axis=0))
    return identify_payload(rotations, wrenches)


def calibrate_contact_detector(
    scenario: Scenario,
    robot: RobotConfig,
    side: str,
    payload: PayloadEstimate,
    config: FTFilterConfig | None = None,
    *,
    q0=None,
    duration: float = 2.0,
    settle_time: float = 0.3,
    period: float = 0.002,
) -> ContactThresholds:
    """Detector thresholds from ``duration`` seconds of contact-free station data.

    The robot holds still at ``q0`` (the scenario's home by default) with the sensor's noise as
    the scenario configures it; the filter's own compensated, low-pass output over the window
    (after ``settle_time``) gives the per-axis statistics, so the thresholds fit the signal the
    detector tests.
    """
    config = config or FTFilterConfig()

    def make_filter():
        return WristFTFilter(robot, side, payload, ContactThresholds.never(), config, period)

    run = _StationRun(scenario, robot, side, q0, make_filter, period)
    run.advance(settle_time + duration)
    return calibrate_contact_thresholds(run.log("wrench_S_compensated", settle_time), config)
