"""The F/T numeric core: payload identification, compensation, low-pass and contact detection."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RollPitchYaw, RotationMatrix

from canopies_drake.controller_config import FTFilterConfig
from canopies_drake.ft_filter import (
    GRAVITY_W,
    ContactDetector,
    LowPassFilter,
    PayloadEstimate,
    add_point_mass,
    calibrate_contact_thresholds,
    estimate_added_mass,
    external_wrench_W,
    identify_payload,
    sigma_upper_bound,
    variance_inflation,
)

MASS = 0.8
COM_S = np.array([0.01, -0.02, -0.07])
F_BIAS = np.array([0.4, -0.3, 1.2])
T_BIAS = np.array([0.02, 0.05, -0.01])


def readings(rotations, mass=MASS, com=COM_S, f_bias=F_BIAS, t_bias=T_BIAS):
    """The sensor's reading at rest: the payload's weight (and its moment about S) plus bias,
    computed from the physics (force on the wrist = weight in S), not from the regressor."""
    out = []
    for R in rotations:
        weight_S = R.T @ (mass * GRAVITY_W)
        out.append(np.concatenate((weight_S + f_bias, np.cross(com, weight_S) + t_bias)))
    return np.array(out)


def random_rotations(n, seed=0):
    rng = np.random.default_rng(seed)
    return [
        RollPitchYaw(rng.uniform(-np.pi, np.pi, 3)).ToRotationMatrix().matrix() for _ in range(n)
    ]


def test_identification_is_exact_without_noise():
    rotations = random_rotations(4)
    est = identify_payload(rotations, readings(rotations))
    assert est.mass == pytest.approx(MASS, abs=1e-12)
    np.testing.assert_allclose(est.com_S, COM_S, atol=1e-12)
    np.testing.assert_allclose(est.force_bias, F_BIAS, atol=1e-12)
    np.testing.assert_allclose(est.torque_bias, T_BIAS, atol=1e-12)
    np.testing.assert_allclose(est.residual_rms, 0.0, atol=1e-12)
    # RotationMatrix objects are accepted as well.
    same = identify_payload([RotationMatrix(R) for R in rotations], readings(rotations))
    assert same.mass == pytest.approx(MASS, abs=1e-12)


def test_identification_is_close_with_noise_and_reports_the_residual():
    rng = np.random.default_rng(1)
    rotations = random_rotations(12, seed=2)
    rotations = [R for R in rotations for _ in range(50)]  # 50 noisy samples per pose
    std = np.array([0.05] * 3 + [0.005] * 3)
    noisy = readings(rotations) + std * rng.standard_normal((len(rotations), 6))
    est = identify_payload(rotations, noisy)
    assert est.mass == pytest.approx(MASS, rel=0.005)
    np.testing.assert_allclose(est.com_S, COM_S, atol=1e-3)
    np.testing.assert_allclose(est.force_bias, F_BIAS, atol=0.01)
    np.testing.assert_allclose(est.torque_bias, T_BIAS, atol=1e-3)
    np.testing.assert_allclose(est.residual_rms, std, rtol=0.1)


@pytest.mark.parametrize(
    "rotations",
    [
        [np.eye(3)] * 10,  # one orientation
        [np.eye(3), RotationMatrix.MakeXRotation(1.0).matrix()] * 5,  # two orientations
        # Turning about the vertical keeps gravity fixed in S: as good as one orientation.
        [RotationMatrix.MakeZRotation(a).matrix() for a in np.linspace(0, 3, 8)],
        # Three orientations, but within a degree of each other.
        [
            RotationMatrix.MakeXRotation(a).matrix() @ RotationMatrix.MakeYRotation(a).matrix()
            for a in (0.0, 0.01, -0.01)
        ],
    ],
)
def test_identification_refuses_poses_that_cannot_separate_the_unknowns(rotations):
    with pytest.raises(ValueError, match="at least 3 sufficiently different"):
        identify_payload(rotations, readings(rotations))


def test_three_different_orientations_suffice():
    rotations = [RotationMatrix.MakeXRotation(a).matrix() for a in (0.0, 0.8, 1.6)]
    est = identify_payload(rotations, readings(rotations))
    np.testing.assert_allclose(est.com_S, COM_S, atol=1e-10)


def test_identification_rejects_the_opposite_sign_convention():
    rotations = random_rotations(5)
    with pytest.raises(ValueError, match="weight pointing down"):
        identify_payload(rotations, -readings(rotations))


def estimate():
    return PayloadEstimate(MASS, COM_S, F_BIAS, T_BIAS)


def test_compensation_leaves_exactly_an_external_push():
    R = random_rotations(1, seed=5)[0]
    push_S = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    np.testing.assert_allclose(estimate().compensate(R, readings([R])[0]), 0.0, atol=1e-12)
    np.testing.assert_allclose(estimate().compensate(R, readings([R])[0] + push_S), push_S)
    # Batched: one row per orientation.
    Rs = random_rotations(3, seed=6)
    np.testing.assert_allclose(estimate().predict(Rs), readings(Rs), atol=1e-12)


def test_a_point_mass_added_matches_the_combined_payload():
    m, p = 0.3, np.array([0.0, 0.01, -0.25])
    combined_com = (MASS * COM_S + m * p) / (MASS + m)
    Rs = random_rotations(6, seed=7)
    truth = readings(Rs, mass=MASS + m, com=combined_com)
    with_bunch = add_point_mass(estimate(), m, p)
    np.testing.assert_allclose(with_bunch.compensate(Rs, truth), 0.0, atol=1e-12)
    back = add_point_mass(with_bunch, -m, p)  # released
    assert back.mass == pytest.approx(MASS)
    np.testing.assert_allclose(back.com_S, COM_S, atol=1e-12)


def test_added_mass_is_weighed_from_a_static_window():
    m, p = 0.25, np.array([0.004, -0.006, -0.27])
    combined_com = (MASS * COM_S + m * p) / (MASS + m)
    R = random_rotations(1, seed=8)[0]
    rng = np.random.default_rng(9)
    std = np.array([0.05] * 3 + [0.005] * 3)
    window = readings([R] * 100, mass=MASS + m, com=combined_com)
    window += std * rng.standard_normal(window.shape)
    prior = np.array([0.0, 0.0, -0.15])  # the TCP: the bunch hangs somewhere below it
    mass, p_fit = estimate_added_mass(estimate(), R, window, prior)
    assert mass == pytest.approx(m, rel=0.02)
    # Across gravity the point is fitted from the torque; along it, the prior is kept.
    g = R.T @ GRAVITY_W / 9.81
    np.testing.assert_allclose(p_fit - (p_fit @ g) * g, p - (p @ g) * g, atol=3e-3)
    assert p_fit @ g == pytest.approx(prior @ g)
    compensated = add_point_mass(estimate(), mass, p_fit).compensate(R, window).mean(axis=0)
    np.testing.assert_allclose(compensated, 0.0, atol=0.02)


def test_external_wrench_is_the_push_at_the_tcp_in_world():
    R_WS = random_rotations(1, seed=10)[0]
    p_WS = np.array([0.4, 0.2, 1.1])
    p_ST = np.array([0.0, 0.0, -0.15])
    p_WT = p_WS + R_WS @ p_ST
    F_W, tau_W = np.array([3.0, -4.0, 1.0]), np.array([0.1, 0.0, -0.2])
    # What the sensor reads for a push (F, τ) applied at T: the same wrench, moved to S.
    f_S = R_WS.T @ F_W
    tau_S = R_WS.T @ tau_W + np.cross(p_ST, f_S)
    h = external_wrench_W(R_WS, p_WS, p_WT, np.concatenate((f_S, tau_S)))
    np.testing.assert_allclose(h, np.concatenate((F_W, tau_W)), atol=1e-12)


def gain(lpf, frequency, period, cycles=40):
    """Steady-state amplitude ratio of the filter for a unit sinusoid."""
    t = np.arange(int(cycles / frequency / period)) * period
    x = np.sin(2 * np.pi * frequency * t)
    lpf.reset()
    y = np.array([lpf.step(np.full(6, xi))[0] for xi in x])
    tail = slice(len(t) // 2, None)  # past the transient, a whole number of cycles
    s, c = np.sin(2 * np.pi * frequency * t[tail]), np.cos(2 * np.pi * frequency * t[tail])
    return np.hypot(2 * np.mean(y[tail] * s), 2 * np.mean(y[tail] * c))


@pytest.mark.parametrize("cutoff", [5.0, 20.0, 100.0])
def test_low_pass_is_minus_3_db_at_its_cutoff(cutoff):
    period = 0.002
    lpf = LowPassFilter(cutoff, period)
    assert gain(lpf, cutoff, period) == pytest.approx(1 / np.sqrt(2), abs=0.005)
    assert gain(lpf, cutoff / 10, period) == pytest.approx(1 / np.sqrt(1.01), abs=0.005)
    if 10 * cutoff < 0.5 / period:
        assert gain(lpf, 10 * cutoff, period) < 0.105  # first order: −20 dB a decade or more


def test_low_pass_passes_constants_and_restarts_cleanly():
    lpf = LowPassFilter(20.0, 0.002)
    value = np.array([1.0, -2.0, 3.0, 0.1, 0.2, 0.3])
    for _ in range(300):
        y = lpf.step(value)
    np.testing.assert_allclose(y, value, rtol=1e-9)
    lpf.reset(-value)
    np.testing.assert_allclose(lpf.step(-value), -value)  # at rest at the new value: no transient
    with pytest.raises(ValueError, match="Nyquist"):
        LowPassFilter(300.0, 0.002)


def filtered_noise(n, seed, std=(0.05, 0.05, 0.05, 0.005, 0.005, 0.005)):
    rng = np.random.default_rng(seed)
    lpf = LowPassFilter(20.0, 0.002)
    return np.array([lpf.step(np.asarray(std) * rng.standard_normal(6)) for _ in range(n)])


def test_detector_is_quiet_on_noise_and_fires_on_a_push():
    config = FTFilterConfig()
    period = 0.002
    thresholds = calibrate_contact_thresholds(filtered_noise(1000, seed=11), config, period)
    np.testing.assert_array_less(config.threshold_sigma * thresholds.std, thresholds.threshold)
    detector = ContactDetector(thresholds, config, period)
    assert not any(detector.step(w) for w in filtered_noise(10_000, seed=12))  # 20 s of noise
    push = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    flags = [detector.step(push + w) for w in filtered_noise(50, seed=13)]
    # Contact starts once the push has lasted min_contact_time (5 samples at 2 ms) and stays.
    needed = round(config.min_contact_time / period)
    assert flags.index(True) == needed - 1 and all(flags[needed - 1 :])


def test_sigma_upper_bound_is_the_99_percent_bound_of_a_sample_deviation():
    """Against χ² draws: σ̂ / σ falls below 1 / bound(1, n) in 1 % of samples of n."""
    rng = np.random.default_rng(5)
    for n in (10, 35, 200):
        ratio = np.sqrt(rng.chisquare(n - 1, 400_000) / (n - 1))  # σ̂ / σ
        assert np.quantile(ratio, 0.01) == pytest.approx(1.0 / sigma_upper_bound(1.0, n), rel=0.015)


@pytest.mark.parametrize("period", [0.01, 0.002])
def test_variance_inflation_gives_the_spread_of_a_low_passed_variance(period):
    """The variance of the sample variance of n low-passed noise samples is 2 σ⁴ / n_eff, with
    n_eff = n / variance_inflation."""
    n = 35 if period == 0.01 else 175
    rng = np.random.default_rng(6)
    lpf = LowPassFilter(20.0, period, size=4000)
    lpf.step(rng.standard_normal(4000))
    for _ in range(200):  # settle: the windows start in steady state
        lpf.step(rng.standard_normal(4000))
    windows = np.array([lpf.step(rng.standard_normal(4000)) for _ in range(n)])
    variances = windows.var(axis=0)
    sigma2 = variances.mean()
    n_eff = n / variance_inflation(20.0, period)
    assert 2 * sigma2**2 / variances.var() == pytest.approx(n_eff, rel=0.12)
    assert n_eff < n


def test_a_short_zeroing_window_gives_no_false_contacts():
    """The harvest zeroes over 0.35 s at 100 Hz: 35 samples. With k σ̂ from so few, the six axes
    saw ~5 false contacts a minute on noise alone; with the upper bound σ⁺, none in 15 min."""
    config, period = FTFilterConfig(), 0.01
    std = np.array([0.5, 0.5, 0.5, 0.05, 0.05, 0.05])  # 10x the field's noise: the floor is moot
    onsets = 0
    for seed in range(30):
        rng = np.random.default_rng(100 + seed)
        lpf = LowPassFilter(config.cutoff_hz, period)
        w = np.array([lpf.step(std * rng.standard_normal(6)) for _ in range(35 + 3000)])
        thresholds = calibrate_contact_thresholds(w[:35], config, period)
        detector, previous = ContactDetector(thresholds, config, period), False
        for sample in w[35:]:
            contact = detector.step(sample)
            onsets += contact and not previous
            previous = contact
    assert onsets == 0


def test_detector_ignores_spikes_and_releases_with_hysteresis():
    config = FTFilterConfig(min_contact_time=0.01, min_release_time=0.05, hysteresis=0.5)
    period = 0.002
    thresholds = calibrate_contact_thresholds(filtered_noise(1000, seed=14), config, period)
    detector = ContactDetector(thresholds, config, period)
    above = thresholds.mean + 1.5 * thresholds.threshold * np.eye(6)[2]
    between = thresholds.mean + 0.75 * thresholds.threshold * np.eye(6)[2]
    quiet = thresholds.mean
    # A spike shorter than min_contact_time (4 samples < 5) does not toggle the flag.
    assert not any(detector.step(w) for w in [above] * 4 + [quiet] * 10)
    assert [detector.step(above) for _ in range(5)][-1]
    # Between the release and contact thresholds, contact holds however long it lasts.
    assert all(detector.step(between) for _ in range(200))
    # Below the release threshold it ends after min_release_time (25 samples), not before.
    flags = [detector.step(quiet) for _ in range(30)]
    assert flags.index(False) == 24


def test_config_loads_from_yaml_and_validates():
    config = yaml_load_typed(
        schema=FTFilterConfig,
        data="cutoff_hz: 10.0\nthreshold_sigma: 4.0\n",
        defaults=FTFilterConfig(),
    )
    assert (config.cutoff_hz, config.threshold_sigma, config.hysteresis) == (10.0, 4.0, 0.5)
    with pytest.raises(ValueError, match="hysteresis"):
        FTFilterConfig(hysteresis=1.5).validate()
