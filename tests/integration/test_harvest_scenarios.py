"""Every scenario runs, and the harvest experiments of Section 6.2 hold their claims."""

import numpy as np
import pytest

from canopies_drake.config import CONFIGS_DIR
from canopies_drake.runner import simulate
from canopies_drake.scenarios import load_scenario

SCENARIOS = sorted(p.stem for p in (CONFIGS_DIR / "scenarios").glob("*.yaml"))


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_runs_a_short_version_safely(name):
    run = simulate(load_scenario(name, ["duration=1.0"]))
    summary = run.summary
    assert run.interruption is None and summary["interrupted"] is None
    assert summary["simulated_time_s"] == pytest.approx(1.0)
    assert isinstance(summary["verdict"]["pass"], bool)
    if summary["experiment"] != "hold":
        assert summary["verdict"]["safety_respected"], summary["min_cbf_margin_m"]
        assert summary["largest_limit_excess"] < 1e-3
    assert len(run.arrays["t"]) == 101  # logged every 10 ms from 0 to 1 s


@pytest.mark.slow
def test_autonomous_harvest_puts_the_bunch_in_the_box_without_help():
    run = simulate(load_scenario("autonomous_harvest"))
    verdict = run.summary["verdict"]
    assert verdict["pass"], verdict
    assert verdict["bunches_in_box"] == 1 and "help_then_guided_then_autonomous" not in verdict
    kinds = [e["kind"] for e in run.events]
    assert "help_request" not in kinds
    assert kinds.index("grasp") < kinds.index("cut") < kinds.index("release")
    # Measured joint speeds within 1.05x their limits (controller.velocity_headroom: the torso
    # lift's servo overshot to 1.077x under a command at the limit).
    assert run.summary["largest_velocity_ratio"] <= 1.05


@pytest.mark.slow
def test_semi_autonomous_harvest_asks_is_guided_waits_3_s_then_cuts_on_its_own():
    run = simulate(load_scenario("semi_autonomous_harvest"))
    verdict = run.summary["verdict"]
    assert verdict["pass"], verdict
    assert verdict["bunches_in_box"] == 1
    events = [(e["kind"], e["phase"]) for e in run.events]
    order = [
        ("help_request", "ask_human"),
        ("transition", "guided"),
        ("guided_end", "close_gripper"),
        ("grasp", "cut"),
        ("cut", "pre_release"),
        ("release", "home"),
    ]
    positions = [events.index(e) for e in order]
    assert positions == sorted(positions), events
    (guided_end,) = [e for e in run.events if e["kind"] == "guided_end"]
    assert guided_end["no_contact_s"] >= 3.0  # the 3 s without contact before the return
    assert run.summary["no_contact_before_return_s"] >= 3.0


@pytest.mark.slow
def test_the_wrist_camera_finds_a_peduncle_the_head_cannot_see():
    # Figure 3's wrist branch: a leaf hides the peduncle from the head's low line of sight;
    # the straight-on wrist view is blocked too, the view from above finds it: no help.
    run = simulate(load_scenario("wrist_retry_harvest"))
    verdict = run.summary["verdict"]
    assert verdict["pass"], verdict
    kinds = [e["kind"] for e in run.events]
    assert "help_request" not in kinds and "guided_end" not in kinds
    (grasp,) = [e for e in run.events if e["phase"] == "pre_grasp"]
    assert grasp["camera"] == "wrist" and grasp["confidence"] >= 0.9
    views = [e["view"] for e in run.events if e["phase"] == "detect_wrist"]
    assert views == sorted(views) and views[-1] == grasp["view"]


@pytest.mark.slow
def test_help_is_asked_only_after_every_reachable_wrist_view_failed():
    run = simulate(load_scenario("semi_autonomous_harvest", ["duration=14.0"]))
    (first, *_) = [e for e in run.events if e["phase"] == "move_to_view"]
    tried = [e["view"] for e in run.events if e["phase"] == "detect_wrist"]
    assert tried == first["views_reachable"] and tried
    help_request = next(e for e in run.events if e["kind"] == "help_request")
    last_look = max(e["time"] for e in run.events if e["phase"] == "detect_wrist")
    assert help_request["time"] > last_look


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 3])
def test_a_random_row_is_harvested_bunch_by_bunch(seed):
    # Seed 1: three visible bunches. Seed 3: the second needs help (the wrist camera misses
    # its peduncle) and, while it is guided, the parked right arm is carried to its elbow
    # singularity, where exact tracking rows thrashed the whole robot (hqp.tasks).
    run = simulate(load_scenario("random_row_harvest", [f"vineyard.random_bunches.seed={seed}"]))
    verdict = run.summary["verdict"]
    assert verdict["pass"], (verdict, run.summary["min_cbf_margin_m"])
    assert verdict["bunches_in_box"] == 3
    assert sum(e["kind"] == "release" for e in run.events) == 3
    base = run.arrays["joint_position_measured"][:, :3]  # parked (harvest.held): x, y, yaw
    assert np.ptp(base, axis=0).max() < 1e-3, np.ptp(base, axis=0)


@pytest.mark.slow
def test_the_autonomous_harvest_at_1_khz_puts_the_bunch_in_the_box_safely():
    """The same HQP at ten times the paper's rate (controller.rate_hz, the plant stepping at
    1 ms too): the harvest passes, the measured joint speeds within 1.05x their limits."""
    run = simulate(
        load_scenario("autonomous_harvest", ["controller.rate_hz=1000", "station.time_step=0.001"])
    )
    verdict = run.summary["verdict"]
    assert verdict["pass"] and verdict["bunches_in_box"] == 1, verdict
    assert run.summary["largest_velocity_ratio"] <= 1.05
