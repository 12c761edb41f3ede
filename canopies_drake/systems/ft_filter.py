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

Zeroing (``config.zero_time`` > 0). A real F/T sensor has an unknown bias, and its noise is
whatever it is; a robot zeroes it at start. Over the last ``zero_time`` of the warm-up, while
the robot holds still (a measured joint moving more than ``_STILL`` per update restarts the
window), the filter averages its filtered compensated wrench: the mean is the
detector's bias (the detector tests |w − mean|, and h_ext is w − mean), the spread sets the
thresholds, k σ⁺ + floor (:func:`canopies_drake.ft_filter.contact_threshold`). Out of
contact (and not weighing) the bias then follows the compensated wrench with time constant
``config.drift_time_constant``: a sensor's slow drift, and the payload model's pose-dependent
error as the arm moves. And whenever the robot holds still out of contact, each sample whose
deviation from the bias is below the release threshold joins the noise estimate (its memory
``drift_time_constant`` too), so σ⁺ tightens from the zeroing window's 35 samples (1.57 σ̂)
toward σ (1.05 σ̂ after 20 s still): the detector keeps its sensitivity without the false
contacts a short window gives. The ``thresholds`` the filter is built with hold until it has zeroed,
and for good if the robot never held still for a window of ``_MIN_ZERO_SAMPLES``.

The wrist pose comes from Drake's kinematics on the shared robot model
(:class:`WristKinematics`) and each tick's arithmetic from one numba kernel over the
:mod:`canopies_drake.ft_filter` steps.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.ft_filter import (
    GRAVITY_W,
    ContactDetector,
    ContactThresholds,
    FTFilterConfig,
    LowPassFilter,
    PayloadEstimate,
    add_point_mass,
    compensate_sample,
    contact_threshold,
    detector_step,
    external_wrench_sample,
    fit_point_from_torque,
    lowpass_step,
    variance_inflation,
)
from canopies_drake.joint_order import NUM_MEASURED, SIDES
from canopies_drake.robot_config import RobotConfig
from canopies_drake.systems.end_effectors import FramePoses

__all__ = ["WristFTFilter", "WristKinematics"]

# The filter's state vector, by offset: the low-pass [x_prev, y_prev] (12), the detector
# [in contact, count] (2), the payload state (18), the updates left in the warm-up (1), the
# filtered compensated wrench (6), then the detector's [mean, threshold, release] (3 x 6), the
# zeroing window's [samples, Σ w, Σ w²] (13), the last measured joints (19) and the noise
# estimate [effective samples, their Σ (w − mean)²] (7).
_LPF0, _DETECTOR0, _PAYLOAD0, _WARMUP, _COMPENSATED0 = 0, 12, 14, 32, 33
_FIELDS0, _ZERO0, _Q0, _NOISE0, _STATE_SIZE = 39, 57, 70, 89, 96
_FIELDS = slice(_FIELDS0, _ZERO0)
#: A measured joint moving more than this per update [rad or m] is not holding still.
_STILL = 1e-4
#: The fewest samples a zeroing window needs.
_MIN_ZERO_SAMPLES = 10
_PAYLOAD = slice(_PAYLOAD0, _WARMUP)
# Payload state: mode, weighed mass and point (S), samples so far, Σ g_S, Σ τ residual,
# Σ g·f residual, Σ |g|², then the extra point mass [m, p_S] applied at the last tick.
_NONE, _WEIGHING, _WEIGHED = 0.0, 1.0, 2.0
_APPLIED0 = _PAYLOAD0 + 14
_ZERO3, _NO_EXTRA = np.zeros(3), np.zeros(4)
_ZERO3.setflags(write=False)
_NO_EXTRA.setflags(write=False)


class WristKinematics:
    """R_WS, p_WS and p_WT of one wrist (S = ``{side}_tool_link``, T = ``{side}_tcp``) from the
    19 measured joint positions (:class:`canopies_drake.systems.end_effectors.FramePoses`)."""

    def __init__(self, robot: RobotConfig, side: str):
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        self._poses = FramePoses(robot, (f"{side}_tool_link",))
        plant = self._poses.plant
        context = plant.CreateDefaultContext()
        X_ST = plant.GetFrameByName(f"{side}_tcp").CalcPose(
            context, plant.GetFrameByName(f"{side}_tool_link")
        )
        self.R_ST, self.p_ST = X_ST.rotation().matrix(), X_ST.translation()

    def X_WS(self, q: np.ndarray) -> np.ndarray:
        """The 4 x 4 pose of S in W at measured joint positions ``q`` (19)."""
        return self._poses.poses(q)[0]

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_WS, p_WS, p_WT) at measured joint positions ``q`` (19)."""
        X_WS = self.X_WS(q)
        R_WS, p_WS = X_WS[:3, :3], X_WS[:3, 3]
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
        - wrench_S_sampled         # 6: the raw reading the last update used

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
        self._zero_samples = round(config.zero_time / period)
        self._drift = (
            1.0 - math.exp(-period / config.drift_time_constant)
            if (config.drift_time_constant > 0)
            else 0.0
        )
        d = self._detector
        self._detector_fields = np.array([d.thresholds.mean, d.thresholds.threshold, d.release])
        self._config, self._hysteresis = config, config.hysteresis
        self._inflation = variance_inflation(config.cutoff_hz, period)
        # The noise estimate's memory [effective samples]: as long as the bias's.
        self._noise_memory = config.drift_time_constant / period / self._inflation
        initial = np.zeros(_STATE_SIZE)
        # Updates left before detecting; also the default, for contexts never initialized.
        initial[_WARMUP] = self._warmup_samples
        initial[_FIELDS] = self._detector_fields.ravel()
        self._state = self.DeclareDiscreteState(BasicVector(initial))
        # h_ext and the contact flag, each its own group so that its port reads the state.
        self._h = self.DeclareDiscreteState(6)
        self._contact = self.DeclareDiscreteState(1)
        # The raw reading each update used: logging it records what the filter saw (the
        # sensor's output between updates carries the next sample's noise already).
        self._raw = self.DeclareDiscreteState(6)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("wrench_W_external", self._h)
        self.DeclareStateOutputPort("contact", self._contact)
        self.DeclareStateOutputPort("wrench_S_sampled", self._raw)
        self.DeclareVectorOutputPort(
            "wrench_S_compensated",
            6,
            lambda context, out: out.SetFromVector(
                context.get_discrete_state(self._state).value()[_COMPENSATED0:_FIELDS0]
            ),
            {self.discrete_state_ticket(self._state)},
        )
        self._payload_fields = _fields(payload)
        lpf, k = self._lowpass, self._kinematics
        self._constants = np.array([lpf.a, lpf.b, d.enter_samples, d.leave_samples, *k.p_ST])

    def added_payload(self, context) -> tuple[float, np.ndarray]:
        """The extra point mass (kg) and its position in S (m) applied at the last update: from
        ``payload_mass_added`` or, after weighing, the weighed one (0 and zeros if none)."""
        state = context.get_discrete_state(self._state).value()[_PAYLOAD]
        return float(state[14]), state[15:18].copy()

    def detector_thresholds(self, context) -> ContactThresholds:
        """The detector's calibration at the last update: the bias (mean), the noise estimate
        σ̂ (std; zeros before zeroing) and the contact threshold, per axis."""
        state = context.get_discrete_state(self._state).value()
        fields, noise = state[_FIELDS].reshape(3, 6), state[_NOISE0:_STATE_SIZE]
        std = np.sqrt(noise[1:] / noise[0]) if noise[0] > 0 else np.zeros(6)
        return ContactThresholds(fields[0].copy(), std, fields[1].copy())

    def _port_payload(self, context) -> tuple[float, np.ndarray]:
        if not self._added.HasValue(context):
            return 0.0, _ZERO3
        value = self._added.Eval(context)
        if value[0] == 0:
            return 0.0, _ZERO3
        k = self._kinematics
        return float(value[0]), k.p_ST + k.R_ST @ value[1:]

    def _initialize(self, context, discrete_state):
        R_WS, _, _ = self._kinematics.poses(self._q.Eval(context))
        mass, p_S = self._port_payload(context)
        payload = self._payload
        state = discrete_state.get_mutable_value(self._state)
        if not np.isnan(mass) and mass != 0:  # NaN: weighed later, from the identified payload
            payload = add_point_mass(payload, mass, p_S)
            state[_PAYLOAD][14], state[_PAYLOAD][15:18] = mass, p_S
        wrench = self._wrench.Eval(context)
        discrete_state.get_mutable_value(self._raw)[:] = wrench
        compensated = payload.compensate(R_WS, wrench)
        state[_LPF0:_DETECTOR0] = np.concatenate((compensated, compensated))
        state[_WARMUP] = self._warmup_samples
        state[_COMPENSATED0:_FIELDS0] = compensated
        state[_FIELDS] = self._detector_fields.ravel()
        state[_ZERO0:_Q0] = 0.0
        state[_Q0:_NOISE0] = self._q.Eval(context)
        state[_NOISE0:_STATE_SIZE] = 0.0
        discrete_state.get_mutable_value(self._h)[:] = 0.0
        discrete_state.get_mutable_value(self._contact)[:] = 0.0

    def _update(self, context, discrete_state):
        wrench = self._wrench.Eval(context)
        discrete_state.get_mutable_value(self._raw)[:] = wrench
        q = self._q.Eval(context)
        X_WS = self._kinematics.X_WS(q)
        all_state = discrete_state.get_mutable_value(self._state)
        state = all_state[_PAYLOAD]
        mass, p_S = self._port_payload(context)
        weighing = False
        if math.isnan(mass):
            if state[0] == _NONE:
                state[:14] = 0.0
                state[0] = _WEIGHING
            if state[0] == _WEIGHING:
                weighing = True
                self._accumulate(state, X_WS[:3, :3], wrench)
                if state[5] >= self._weigh_samples:
                    n = state[5]
                    weighed = state[12] / state[13]
                    state[1] = weighed
                    state[2:5] = fit_point_from_torque(
                        weighed * state[6:9] / n, state[9:12] / n, p_S
                    )
                    state[0] = _WEIGHED
            extra = (state[1], state[2:5].copy()) if state[0] == _WEIGHED else (0.0, _ZERO3)
        else:
            state[0] = _NONE
            extra = (mass, p_S) if mass != 0 else (0.0, _ZERO3)
        fields, extra_vector = self._payload_fields, _NO_EXTRA
        if extra[0] != 0:
            fields = _fields(add_point_mass(self._payload, *extra))
            extra_vector = np.array([extra[0], *extra[1]])

        if all_state[_WARMUP] > 0:
            all_state[_WARMUP] -= 1
        warming = all_state[_WARMUP] > 0
        contact = discrete_state.get_mutable_value(self._contact)
        _tick(
            wrench,
            X_WS,
            fields,
            extra_vector,
            weighing or warming,
            self._constants,
            all_state[_FIELDS].reshape(3, 6),
            all_state,
            discrete_state.get_mutable_value(self._h),
            contact,
        )
        if self._zero_samples:
            self._zero(all_state, q, warming, weighing or contact[0] > 0.5)

    def _zero(self, state, q, warming: bool, busy: bool) -> None:
        """Zeroing and drift (module docstring), from this update's filtered wrench."""
        w = state[_COMPENSATED0:_FIELDS0]
        window = state[_ZERO0:_Q0]
        still = float(np.max(np.abs(q - state[_Q0:_NOISE0]))) <= _STILL
        state[_Q0:_NOISE0] = q
        if warming:
            if not still:
                window[:] = 0.0  # restart: the window must be still throughout
            elif state[_WARMUP] <= self._zero_samples:  # the last zero_time of the warm-up
                window[0] += 1.0
                window[1:7] += w
                window[7:13] += w * w
            return
        fields = state[_FIELDS].reshape(3, 6)
        noise = state[_NOISE0:_STATE_SIZE]
        if window[0] >= _MIN_ZERO_SAMPLES:  # the warm-up just ended on a still window: zero
            n = window[0]
            mean = window[1:7] / n
            variance = np.maximum(window[7:13] / n - mean * mean, 0.0)
            noise[0] = n / self._inflation
            noise[1:] = noise[0] * variance
            fields[0] = mean
            self._set_thresholds(fields, noise)
            window[:] = 0.0
        elif window[0] > 0:
            window[:] = 0.0  # too short to zero: the given thresholds stay
        elif not busy and self._drift:
            fields[0] += self._drift * (w - fields[0])
            deviation = w - fields[0]
            if still and noise[0] > 0 and np.all(np.abs(deviation) < fields[2]):
                self._refine_noise(fields, noise, deviation)

    def _refine_noise(self, fields, noise, deviation) -> None:
        """One more still, contact-free sample in the noise estimate (module docstring): the
        thresholds tighten toward k σ as the estimate firms up."""
        noise[0] += 1.0 / self._inflation
        noise[1:] += deviation * deviation / self._inflation
        if noise[0] > self._noise_memory:  # forget the oldest: a noise that changes is followed
            noise[1:] *= self._noise_memory / noise[0]
            noise[0] = self._noise_memory
        self._set_thresholds(fields, noise)

    def _set_thresholds(self, fields, noise) -> None:
        std = np.sqrt(noise[1:] / noise[0])
        fields[1] = contact_threshold(std, noise[0], self._config)
        fields[2] = self._hysteresis * fields[1]

    def _accumulate(self, state, R_WS, wrench) -> None:
        g = R_WS.T @ GRAVITY_W
        residual = self._payload.compensate(R_WS, wrench)
        state[5] += 1
        state[6:9] += g
        state[9:12] += residual[3:]
        state[12] += g @ residual[:3]
        state[13] += g @ g


def _fields(payload: PayloadEstimate) -> np.ndarray:
    """[m, c_S, f_bias, τ_bias] (10) of a payload, as :func:`_tick` takes it."""
    return np.concatenate(([payload.mass], payload.com_S, payload.force_bias, payload.torque_bias))


@numba.njit(cache=True)
def _tick(wrench, X_WS, payload, extra, gated, constants, detector_fields, state, h, contact):
    """One filter tick, in place on the filter's ``state`` vector and the outputs ``h`` and
    ``contact``: compensate the reading with ``payload`` (its fields, the ``extra`` point mass
    [m, p_S] already added), restart the low-pass if the extra mass differs from the last
    tick's, filter, detect (reset and no contact while ``gated``), and h_ext from the filtered
    wrench in contact, else 0. ``constants`` = [a, b (low-pass), samples to enter and to leave
    contact, p_ST]; ``detector_fields`` = [mean, threshold, release] (3 x 6)."""
    R_WS, p_WS = X_WS[:3, :3], X_WS[:3, 3]
    x = np.empty(6)
    compensate_sample(R_WS, wrench, payload[0], payload[1:4], payload[4:7], payload[7:10], x)
    lpf = state[_LPF0:_DETECTOR0]
    changed = False
    for i in range(4):
        changed = changed or state[_APPLIED0 + i] != extra[i]
        state[_APPLIED0 + i] = extra[i]
    if changed:
        lpf[:6] = x
        lpf[6:] = x
    lowpass_step(constants[0], constants[1], lpf, x, lpf)
    filtered = lpf[6:]
    state[_COMPENSATED0 : _COMPENSATED0 + 6] = filtered
    detector = state[_DETECTOR0:_PAYLOAD0]
    in_contact = False
    if gated:
        detector[:] = 0.0
    else:
        mean, threshold, release = detector_fields[0], detector_fields[1], detector_fields[2]
        in_contact = detector_step(
            detector, filtered, mean, threshold, release, constants[2], constants[3], detector
        )
    contact[0] = 1.0 if in_contact else 0.0
    if in_contact:
        p_ST = constants[4:7]
        p_WT = np.empty(3)
        for i in range(3):
            p_WT[i] = p_WS[i] + R_WS[i, 0] * p_ST[0] + R_WS[i, 1] * p_ST[1] + R_WS[i, 2] * p_ST[2]
        external_wrench_sample(R_WS, p_WS, p_WT, filtered - detector_fields[0], h)
    else:
        h[:] = 0.0


# --- routines on the simulated station --------------------------------------------------------
