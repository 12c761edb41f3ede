"""Section 6.1's laboratory claims, as the scenarios' verdicts."""

import pytest

from canopies_drake.runner import simulate
from canopies_drake.scenarios import load_controller_config, load_scenario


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


@pytest.mark.slow
def test_hand_guided_tool_moves_with_the_push_and_stops_at_each_constraint():
    summary = simulate(load_scenario("hand_guiding_validation")).summary
    assert summary["verdict"]["pass"], summary["verdict"]
    free, *constrained = summary["pushes"]
    # Free space: the tool goes where it is pulled, at about the admittance's F / K_d.
    assert free["moved_along_push_m"] > 0.2
    assert len(constrained) == 3
    margin = load_controller_config().cbf_margin  # the CBFs hold this far outside
    for push in constrained:
        assert push["final_pull_n"] > 25.0  # the operator still pulls ...
        assert push["final_speed_m_s"] < 0.005  # ... and the tool does not move
        # Held at a threshold (plus the margin), not short of it.
        assert abs(push["closest_cbf_m"] - margin) < 1e-3
