"""Wrist F/T pre-processing (Section 6.1.2): payload compensation, low-pass, contact detection.

Plain numpy, with the per-sample steps (one compensation, low-pass and detector step, the external
wrench) as numba kernels that :mod:`canopies_drake.systems.ft_filter` runs at every tick.

Sensor convention (see :mod:`canopies_drake.station.wrist_ft`): a reading ``wrench_S`` = [f; τ]
(N, N·m) is the wrench the tool exerts on the wrist, expressed in the sensor frame S
(``{side}_tool_link``) about S's origin. At rest it reads the payload's weight; a push F on the
tool adds +F.

Payload model. With gravity g_W = [0, 0, −9.81] m/s² and g_S = R_WSᵀ g_W, a payload of mass m
(the tool and whatever it holds) with centre of mass c (in S, m) reads

    f_S = m g_S + f_bias,        τ_S = c × (m g_S) + τ_bias = −[g_S]× (m c) + τ_bias,

linear in the 10 unknowns θ = (m, m c, f_bias, τ_bias): one static pose gives 6 rows
[g_S, 0, I, 0; 0, −[g_S]×, 0, I] θ. Forces fix m and f_bias once g_S takes two values; the
torques fix m c only when the differences of the g_S span a plane (the null space of [d]× is d),
so at least three orientations with gravity directions not all alike are needed.

External wrench for the controller. After compensation (measured − predicted), what remains is
the wrench h applied TO the tool by the environment or the operator (contact, a push), measured
in S about S's origin. The controller takes it in W about the TCP T (``{side}_tcp``):

    f_W = R_WS f_S,        τ_T,W = R_WS τ_S + (p_WS − p_WT) × f_W,

so a push F at T reads h_ext = [F; 0] and a push moves the tool the way it is pushed in the
admittance task (:mod:`canopies_drake.hqp.tasks`).

Contact detection (in the spirit of Lippi et al., 2021, as the paper cites): the thresholds come
from data. A contact-free window of low-pass-filtered compensated wrenches gives each axis's mean
μ and standard deviation σ; an axis is "above" when |w − μ| > k σ⁺ + floor, with σ⁺ the 99 %
upper confidence bound of σ (:func:`sigma_upper_bound`) from the window's effective number of
samples (:func:`variance_inflation`: the low-pass correlates neighbouring samples). A robot
zeroes over a fraction of a second: at the plant's 100 Hz the 0.35 s zeroing window holds 35
samples, worth 21 independent ones, from which σ comes out as much as 35 % low (in 1 % of
windows), and with six axes at k = 4.5 the detector then reported ~4 false contacts a minute
on sensor noise alone. Each one restarted a hand-guided phase's no-contact timer: at 10x the
field's F/T noise the tool went back to work 11 s after the operator let go instead of 3 s.
With σ⁺ (1.57 σ̂ from that window), none in 15 simulated minutes (``tests/test_ft_filter.py``);
the filter system then tightens σ⁺ as the robot holds still
(:mod:`canopies_drake.systems.ft_filter`). Contact starts when some axis has stayed above for
``min_contact_time`` and ends when every axis has stayed below ``hysteresis`` times its
threshold for ``min_release_time``, so isolated noise spikes toggle nothing. Outside contact
the filter's external wrench is zero.
"""

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Self

import numba
import numpy as np

# The scenario's ``ft_filter``; canopies_drake.systems.ft_filter imports it from here too.
from canopies_drake.controller_config import FTFilterConfig
from canopies_drake.spatial import skew

#: Gravity in W (m/s²), the station's.
GRAVITY_W = np.array([0.0, 0.0, -9.81])


# --- payload ------------------------------------------------------------------------------------


def _is_single(R_WS) -> bool:
    return hasattr(R_WS, "matrix") or (isinstance(R_WS, np.ndarray) and R_WS.shape == (3, 3))


def _rotations(R_WS) -> np.ndarray:
    """(n, 3, 3) rotation matrices from one or a sequence of 3 x 3 arrays or RotationMatrix."""
    if _is_single(R_WS):
        R_WS = [R_WS]
    return np.array([R.matrix() if hasattr(R, "matrix") else R for R in R_WS], float).reshape(
        -1, 3, 3
    )


def gravity_in_sensor(R_WS, gravity_W=GRAVITY_W) -> np.ndarray:
    """g_S = R_WSᵀ g_W for one rotation (3,) or a sequence of them (n, 3)."""
    g = np.einsum("nji,j->ni", _rotations(R_WS), np.asarray(gravity_W, float))
    return g[0] if _is_single(R_WS) else g


def payload_regressor(g_S: np.ndarray) -> np.ndarray:
    """The 6 x 10 rows Y with wrench_S = Y θ, θ = (m, m c, f_bias, τ_bias)."""
    Y = np.zeros((6, 10))
    Y[:3, 0] = g_S
    Y[3:, 1:4] = -skew(g_S)
    Y[:3, 4:7] = np.eye(3)
    Y[3:, 7:10] = np.eye(3)
    return Y


@dataclass(frozen=True)
class PayloadEstimate:
    """A payload (mass [kg], centre of mass ``com_S`` in S [m]) and the sensor's constant bias
    (``force_bias`` [N], ``torque_bias`` [N·m]). ``residual_rms`` is the fit's per-axis RMS
    residual [fx fy fz (N), τx τy τz (N·m)] (zeros when the estimate was not fitted)."""

    mass: float
    com_S: np.ndarray
    force_bias: np.ndarray
    torque_bias: np.ndarray
    residual_rms: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(6))

    @property
    def parameters(self) -> np.ndarray:
        """θ = (m, m c, f_bias, τ_bias), 10 entries."""
        return np.concatenate(
            ([self.mass], self.mass * np.asarray(self.com_S), self.force_bias, self.torque_bias)
        )

    def predict(self, R_WS, gravity_W=GRAVITY_W) -> np.ndarray:
        """The reading (6) with no external wrench at orientation R_WS ((n, 6) for n of them)."""
        w = self.mass * gravity_in_sensor(R_WS, gravity_W)
        f = w + self.force_bias
        tau = np.cross(self.com_S, w) + self.torque_bias
        return np.concatenate((f, tau), axis=-1)

    def compensate(self, R_WS, wrench_S) -> np.ndarray:
        """measured − predicted: the external wrench on the tool, in S about S's origin."""
        return np.asarray(wrench_S, float) - self.predict(R_WS)


@numba.njit(cache=True)
def compensate_sample(R_WS, wrench_S, mass, com_S, force_bias, torque_bias, out) -> None:
    """out = :meth:`PayloadEstimate.compensate` of one reading at one 3 x 3 orientation R_WS,
    for a payload given by its fields (the Drake system's per-tick path)."""
    w = np.empty(3)
    for i in range(3):
        w[i] = mass * (
            R_WS[0, i] * GRAVITY_W[0] + R_WS[1, i] * GRAVITY_W[1] + R_WS[2, i] * GRAVITY_W[2]
        )
    out[0] = wrench_S[0] - (w[0] + force_bias[0])
    out[1] = wrench_S[1] - (w[1] + force_bias[1])
    out[2] = wrench_S[2] - (w[2] + force_bias[2])
    out[3] = wrench_S[3] - (com_S[1] * w[2] - com_S[2] * w[1] + torque_bias[0])
    out[4] = wrench_S[4] - (com_S[2] * w[0] - com_S[0] * w[2] + torque_bias[1])
    out[5] = wrench_S[5] - (com_S[0] * w[1] - com_S[1] * w[0] + torque_bias[2])


def identify_payload(
    R_WS_list: Sequence,
    wrench_S_list: Sequence,
    *,
    gravity_W=GRAVITY_W,
    min_spread: float = 0.1,
) -> PayloadEstimate:
    """Least-squares payload and bias from static readings at several orientations.

    ``R_WS_list``: n rotations of S in W (3 x 3 arrays or RotationMatrix); ``wrench_S_list``:
    the n readings (n x 6) taken there, at rest and free of contact. Raises ValueError when the
    orientations cannot determine all 10 unknowns: ``min_spread`` is the smallest accepted second
    singular value of the centred unit gravity directions in S (for three poses, roughly the
    angle in rad between their gravity directions).
    """
    R = _rotations(R_WS_list)
    W = np.asarray(wrench_S_list, float).reshape(-1, 6)
    if len(R) != len(W):
        raise ValueError(f"identify_payload: {len(R)} rotations but {len(W)} wrenches")
    g = gravity_in_sensor(R, gravity_W).reshape(-1, 3)
    u = g / np.linalg.norm(gravity_W)
    spread = np.linalg.svd(u - u.mean(axis=0), compute_uv=False) if len(u) > 1 else np.zeros(2)
    if len(u) < 3 or spread[1] < min_spread:
        raise ValueError(
            "identify_payload: the poses are not rich enough to separate mass, centre of mass "
            "and bias (rank-deficient regressor): need at least 3 sufficiently different wrist "
            f"orientations, with gravity directions in S not all alike; got {len(u)} samples whose "
            f"gravity directions spread {spread[1] if len(spread) > 1 else 0.0:.3g} "
            f"(second singular value; need >= {min_spread})"
        )
    Y = np.concatenate([payload_regressor(gi) for gi in g])
    theta, *_ = np.linalg.lstsq(Y, W.ravel(), rcond=None)
    residual = (W.ravel() - Y @ theta).reshape(-1, 6)
    mass = float(theta[0])
    if mass <= 0:
        raise ValueError(
            f"identify_payload: identified mass {mass:.4g} kg <= 0; the readings must be the "
            "wrench the tool exerts on the wrist (weight pointing down), see "
            "canopies_drake.station.wrist_ft"
        )
    return PayloadEstimate(
        mass=mass,
        com_S=theta[1:4] / mass,
        force_bias=theta[4:7],
        torque_bias=theta[7:10],
        residual_rms=np.sqrt(np.mean(residual**2, axis=0)),
    )


def add_point_mass(estimate: PayloadEstimate, mass: float, p_S) -> PayloadEstimate:
    """The estimate with a point mass [kg] added at ``p_S`` (m, in S), e.g. a grasped bunch.
    A negative mass removes one; the biases are unchanged."""
    total = estimate.mass + mass
    if total <= 0:
        raise ValueError(f"add_point_mass: total mass {total:.4g} kg <= 0")
    com = (estimate.mass * np.asarray(estimate.com_S) + mass * np.asarray(p_S, float)) / total
    return dataclasses.replace(estimate, mass=float(total), com_S=com)


def estimate_added_mass(
    estimate: PayloadEstimate, R_WS, wrench_S_window, p_S=(0.0, 0.0, 0.0)
) -> tuple[float, np.ndarray]:
    """Weighs an extra payload (a grasped bunch) from a static, contact-free window.

    ``R_WS``: the orientation (or one per sample); ``wrench_S_window``: raw readings (n x 6).
    The mass is the least-squares fit of the force residual r = m_a g_S. The returned point
    keeps ``p_S``'s component along gravity (a static pose cannot observe it) and fits the
    perpendicular one from the torque residual τ = p × w, w = m_a g_S: p⊥ = (w × τ)/|w|².
    Returns (mass [kg], p_S [m]); pass both to :func:`add_point_mass`.
    """
    W = np.asarray(wrench_S_window, float).reshape(-1, 6)
    R = _rotations(R_WS)
    if len(R) == 1:
        R = np.repeat(R, len(W), axis=0)
    g = gravity_in_sensor(R).reshape(-1, 3)
    residual = W - estimate.predict(R).reshape(-1, 6)
    mass = float(np.sum(g * residual[:, :3]) / np.sum(g * g))
    return mass, fit_point_from_torque(mass * g.mean(axis=0), residual[:, 3:].mean(axis=0), p_S)


def fit_point_from_torque(w: np.ndarray, tau: np.ndarray, p_prior) -> np.ndarray:
    """The point p where the force ``w`` (a weight, in S) produces the torque τ = p × w about S's
    origin: its component along w from ``p_prior``, the rest p⊥ = (w × τ)/|w|²."""
    p_prior = np.asarray(p_prior, float)
    ww = float(w @ w)
    if ww < 1e-12:
        return p_prior
    return (p_prior @ w) * w / ww + np.cross(w, tau) / ww


# --- external wrench ------------------------------------------------------------------------------


def external_wrench_W(R_WS, p_WS, p_WT, wrench_S) -> np.ndarray:
    """h_ext = [f_W; τ_T,W]: a compensated wrench (in S about S's origin) in W, about T."""
    R = R_WS.matrix() if hasattr(R_WS, "matrix") else np.asarray(R_WS, float)
    h = np.empty(6)
    external_wrench_sample(
        R, np.asarray(p_WS, float), np.asarray(p_WT, float), np.asarray(wrench_S, float), h
    )
    return h


@numba.njit(cache=True)
def external_wrench_sample(R_WS, p_WS, p_WT, wrench_S, out) -> None:
    """out = :func:`external_wrench_W` for a 3 x 3 R_WS (the kernel both paths run)."""
    for i in range(3):
        out[i] = R_WS[i, 0] * wrench_S[0] + R_WS[i, 1] * wrench_S[1] + R_WS[i, 2] * wrench_S[2]
    r = p_WS - p_WT
    for i in range(3):
        out[3 + i] = R_WS[i, 0] * wrench_S[3] + R_WS[i, 1] * wrench_S[4] + R_WS[i, 2] * wrench_S[5]
    out[3] += r[1] * out[2] - r[2] * out[1]
    out[4] += r[2] * out[0] - r[0] * out[2]
    out[5] += r[0] * out[1] - r[1] * out[0]


# --- low-pass -------------------------------------------------------------------------------------


def lowpass_coefficients(cutoff_hz: float, period: float) -> tuple[float, float]:
    """(a, b) of the first-order low-pass y_k = a y_{k−1} + b (x_k + x_{k−1}).

    Tustin's discretisation of 1/(1 + s/ω_c), prewarped so that the discrete gain is exactly
    1/√2 at ``cutoff_hz``; unit DC gain, zero at Nyquist."""
    if not 0 < cutoff_hz < 0.5 / period:
        raise ValueError(
            f"cutoff_hz: expected 0 < cutoff < Nyquist = {0.5 / period:g} Hz, got {cutoff_hz}"
        )
    K = math.tan(math.pi * cutoff_hz * period)
    return (1.0 - K) / (1.0 + K), K / (1.0 + K)


class LowPassFilter:
    """First-order IIR low-pass on vectors of ``size``, with its state (last input and output).

    The state is a plain array ``[x_prev, y_prev]`` so the Drake system can keep it in its
    context and call :meth:`step_state`."""

    def __init__(self, cutoff_hz: float, period: float, size: int = 6):
        self.a, self.b = lowpass_coefficients(cutoff_hz, period)
        self.size = size
        self.state = np.zeros(2 * size)

    def reset(self, value=None) -> None:
        """Restarts at rest at ``value`` (zeros by default): no transient for a constant input."""
        v = np.zeros(self.size) if value is None else np.asarray(value, float)
        self.state = np.concatenate((v, v))

    def step_state(self, state: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(new state, output) for input ``x`` from ``state``, without touching ``self``."""
        new = np.empty(2 * self.size)
        lowpass_step(self.a, self.b, np.asarray(state, float), np.asarray(x, float), new)
        return new, new[self.size :].copy()

    def step(self, x) -> np.ndarray:
        self.state, y = self.step_state(self.state, np.asarray(x, float))
        return y


@numba.njit(cache=True)
def lowpass_step(a, b, state, x, new_state) -> None:
    """One step of the low-pass with coefficients (a, b): ``new_state`` = [x, y] from ``state``
    = [x_prev, y_prev] (``new_state`` may be ``state``)."""
    n = len(x)
    for i in range(n):
        y = a * state[n + i] + b * (x[i] + state[i])
        new_state[i] = x[i]
        new_state[n + i] = y


# --- contact detection ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ContactThresholds:
    """Per-axis calibration of the detector: contact-free ``mean`` and ``std`` of the filtered
    compensated wrench, and the contact ``threshold`` on |w − mean| (N for f, N·m for τ)."""

    mean: np.ndarray
    std: np.ndarray
    threshold: np.ndarray

    @classmethod
    def never(cls) -> Self:
        """Thresholds that never detect contact (for recording calibration windows)."""
        return cls(np.zeros(6), np.zeros(6), np.full(6, np.inf))


#: z of the 1 % lower tail of the standard normal (the χ² quantile of :func:`sigma_upper_bound`).
_Z_01 = -2.3263478740408408


def sigma_upper_bound(std, n: float):
    """The 99 % upper confidence bound of a standard deviation estimated as ``std`` from ``n``
    independent Gaussian samples: ``std · sqrt((n − 1) / χ²₀.₀₁(n − 1))``, the χ² quantile by
    the Wilson–Hilferty approximation (within 1.2 % of the exact one at 10 samples, 0.2 % at 35)."""
    nu = n - 1.0
    chi2 = nu * (1.0 - 2.0 / (9.0 * nu) + _Z_01 * math.sqrt(2.0 / (9.0 * nu))) ** 3
    return std * math.sqrt(nu / chi2)


def variance_inflation(cutoff_hz: float, period: float) -> float:
    """``1 + 2 Σ_k ρ_k²``, ρ_k the autocorrelation at lag k of the low-pass
    (:func:`lowpass_coefficients`) output on white noise, from its impulse response: n
    consecutive outputs weigh a variance as ``n / variance_inflation`` independent samples
    would (1.69 at 20 Hz and 100 Hz, 4.96 at 500 Hz)."""
    a, b = lowpass_coefficients(cutoff_hz, period)
    lags = math.ceil(math.log(1e-12) / math.log(max(abs(a), 1e-12))) + 2
    h = np.empty(lags + 1)
    h[0], h[1:] = b, b * (1.0 + a) * a ** np.arange(lags)
    r = np.correlate(h, h, mode="full")[len(h) - 1 :]
    rho = r[1:] / r[0]
    return 1.0 + 2.0 * float(np.sum(rho * rho))


def contact_threshold(std, n_effective: float, config: FTFilterConfig) -> np.ndarray:
    """k σ⁺ + floor per axis (module docstring), σ⁺ the upper bound of ``std`` (6) measured
    over ``n_effective`` independent samples (at least 2)."""
    floor = np.array([config.force_floor] * 3 + [config.torque_floor] * 3)
    bound = sigma_upper_bound(np.asarray(std, float), max(2.0, n_effective))
    return config.threshold_sigma * bound + floor


def calibrate_contact_thresholds(
    window, config: FTFilterConfig, period: float
) -> ContactThresholds:
    """Thresholds from a contact-free window (n x 6) of filtered, compensated wrenches (what the
    detector will see), sampled every ``period`` [s]: :func:`contact_threshold` per axis."""
    W = np.asarray(window, float).reshape(-1, 6)
    if len(W) < 10:
        raise ValueError(f"calibrate_contact_thresholds: need >= 10 samples, got {len(W)}")
    mean, std = W.mean(axis=0), W.std(axis=0)
    n_effective = len(W) / variance_inflation(config.cutoff_hz, period)
    return ContactThresholds(mean, std, contact_threshold(std, n_effective, config))


class ContactDetector:
    """Contact / no-contact with hysteresis and minimum durations, sampled every ``period``.

    The state is a plain array ``[in_contact (0/1), samples the opposite condition has held]``
    so the Drake system can keep it in its context and call :meth:`step_state`."""

    def __init__(self, thresholds: ContactThresholds, config: FTFilterConfig, period: float):
        self.thresholds = thresholds
        self.release = config.hysteresis * np.asarray(thresholds.threshold)
        # Consecutive samples needed, at least one: a condition lasting t covers t / period ticks.
        self.enter_samples = max(1, math.ceil(config.min_contact_time / period - 1e-9))
        self.leave_samples = max(1, math.ceil(config.min_release_time / period - 1e-9))
        self.state = np.zeros(2)

    def reset(self) -> None:
        self.state = np.zeros(2)

    def step_state(self, state: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, bool]:
        """(new state, in contact) for the filtered compensated wrench ``w`` (6)."""
        new = np.empty(2)
        contact = detector_step(
            np.asarray(state, float),
            np.asarray(w, float),
            np.asarray(self.thresholds.mean, float),
            np.asarray(self.thresholds.threshold, float),
            self.release,
            self.enter_samples,
            self.leave_samples,
            new,
        )
        return new, contact

    def step(self, w) -> bool:
        self.state, contact = self.step_state(self.state, w)
        return contact


@numba.njit(cache=True)
def detector_step(state, w, mean, threshold, release, enter, leave, new_state) -> bool:
    """One step of the detector (see :class:`ContactDetector`): writes ``new_state`` from
    ``state`` (it may be ``state``) and returns whether it is in contact. An axis is above when
    |w − mean| > ``threshold``; entering takes ``enter`` samples with some axis above, leaving
    ``leave`` samples with every axis below ``release``."""
    in_contact, count = state[0] > 0.5, state[1]
    if not in_contact:
        above = False
        for i in range(len(w)):
            if abs(w[i] - mean[i]) > threshold[i]:
                above = True
        count = count + 1.0 if above else 0.0
        if count >= enter:
            in_contact, count = True, 0.0
    else:
        below = True
        for i in range(len(w)):
            if not abs(w[i] - mean[i]) < release[i]:
                below = False
        count = count + 1.0 if below else 0.0
        if count >= leave:
            in_contact, count = False, 0.0
    new_state[0] = 1.0 if in_contact else 0.0
    new_state[1] = count
    return in_contact
