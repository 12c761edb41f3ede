"""Section 6.1's laboratory claims, as the scenarios' verdicts."""

import pytest

from canopies_drake.runner import simulate
from canopies_drake.scenarios import load_scenario


@pytest.mark.slow
def test_posture_level_keeps_the_internal_configuration_and_without_it_it_drifts():
    with_posture = simulate(load_scenario("posture_with")).summary
    without = simulate(load_scenario("posture_without")).summary
    assert with_posture["verdict"]["pass"], with_posture["verdict"]
    assert without["verdict"]["tool_returns_after_each_release"]
    assert max(without["internal_drift_rad"]) > 10 * max(with_posture["internal_drift_rad"])


@pytest.mark.slow
def test_safety_validation_keeps_every_distance_and_limit():
    summary = simulate(load_scenario("safety_validation")).summary
    assert summary["verdict"]["safety_respected"], summary["min_cbf_margin_m"]
    assert summary["largest_limit_excess"] < 1e-3
