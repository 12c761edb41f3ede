"""Section 6.1's laboratory claims, as the scenarios' verdicts."""

import numpy as np
import pytest

from canopies_drake.controller_config import load_controller_config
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


@pytest.mark.slow
def test_hand_guided_tool_moves_with_the_push_and_stops_at_each_constraint():
    run = simulate(load_scenario("hand_guiding_validation"))
    summary = run.summary
    assert summary["verdict"]["pass"], summary["verdict"]
    free, *constrained = summary["pushes"]
    # Free space: the tool goes where it is pulled, at about the admittance's F / K_d.
    assert free["moved_along_push_m"] > 0.2
    assert len(constrained) == 3
    margin = load_controller_config().cbf_margin  # the CBFs hold this far outside
    for push in constrained:
        assert push["final_pull_n"] > 25.0  # the operator still pulls ...
        assert push["final_speed_along_pull_m_s"] < 2e-4  # ... and the tool does not give way
        assert push["final_speed_m_s"] < 0.005
        # Held at a threshold (plus the margin), not short of it.
        assert abs(push["closest_cbf_m"] - margin) < 1e-3
    _the_tool_slides_along_the_base_wall_as_the_pull_s_tangential_part_says(run)


def _the_tool_slides_along_the_base_wall_as_the_pull_s_tangential_part_says(run):
    """What is left of the motion at a constraint (issue 13, item 8: 1-4 mm/s) is the
    admittance's answer to the part of the pull the constraint does not block: pulled toward
    a point below and beside it, the tool held at the base's wall (normal W z) slides over it
    at F_t / K_d, without friction, and stops as the pull turns normal. Figure 9 of the paper
    pulls along the normal, where that part is zero."""
    a, t = run.arrays, run.arrays["t"]
    p, force = a["pose_measured_right"][:, :3], a["operator_wrench_right"][:, :3]
    damping = load_controller_config().guided.damping[0]  # K_d, translational [N·s/m]
    slides = []
    for start in (34.0, 36.0):
        i = np.flatnonzero((t >= start) & (t < start + 1.0))
        v = (p[i[-1]] - p[i[0]]) / (t[i[-1]] - t[i[0]])
        tangential = force[i].mean(axis=0) * [1.0, 1.0, 0.0]
        assert abs(v[2]) < 2e-4  # held at the wall
        np.testing.assert_allclose(v[:2], tangential[:2] / damping, rtol=0.2, atol=2e-4)
        slides.append(np.linalg.norm(v))
    assert slides[1] < 0.8 * slides[0]  # slowing down as the pull turns normal
