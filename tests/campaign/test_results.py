"""The results table: stable columns, rows from a run's summary and events, and a record that
survives a process killed mid-line."""

import json

import pyarrow as pa

from canopies_drake.campaign import results
from canopies_drake.campaign.results import (
    RESULT_COLUMNS,
    RunRecord,
    read_record,
    schema,
    table,
)
from canopies_drake.campaign.spec import Axis, CampaignSpec
from canopies_drake.campaign.worker import Job, bunch_columns, failed_row, summary_row
from canopies_drake.hqp.controller import TickStatus
from canopies_drake.hqp.faults import FAULT_KINDS
from canopies_drake.leaf_geometry import HEAD_VIEWPOINT
from canopies_drake.scenarios import load_scenario
from canopies_drake.station_config import BunchConfig


def _spec() -> CampaignSpec:
    return CampaignSpec(
        scenario="semi_autonomous_harvest",
        runs=3,
        axes=[
            Axis(path="station.wrist_ft.seed", integers=[0, 9]),
            Axis(path="station.wrist_ft.force_noise_std", uniform=[0.0, 0.1]),
            Axis(path="velocity_scale", choice=[0.5, 1]),
            Axis(path="harvest.grip_time", choice=[1, 2]),
            Axis(path="perception", choice_text=["scripted", "rendered"]),
        ],
    )


def test_the_table_names_its_kinds_as_the_controller_does():
    assert results.FAULT_KINDS == FAULT_KINDS
    assert results.TICK_STATUSES == tuple(s.name.lower() for s in sorted(TickStatus))


def test_columns_are_run_then_the_axes_then_the_results_typed_by_distribution():
    s = schema(_spec())
    axes = [a.path for a in _spec().axes]
    assert s.names == ["run", *axes, *RESULT_COLUMNS]
    types = [s.field(p).type for p in axes]
    assert types == [pa.int64(), pa.float64(), pa.float64(), pa.int64(), pa.string()]
    assert s.field("passed").type == pa.bool_() and s.field("error").type == pa.string()


def _harvest_summary() -> dict:
    return {
        "experiment": "harvest",
        "simulated_time_s": 60.0,
        "wall_time_s": 20.0,
        "interrupted": None,
        "verdict": {
            "bunches_in_box": 2,
            "all_bunches_in_box": True,
            "safety_respected": True,
            "finished": True,
            "help_then_guided_then_autonomous": True,
            "pass": True,
            "no_faults": True,
        },
        "min_cbf_margin_m": {"joint_limits": 0.01, "self_collisions": 0.02, "virtual_walls": 0.3},
        "largest_limit_excess": 0.0,
        "solver_status_counts": {"0": 5, "1": 90, "4": 3},
        "tick_time_median_us": 300.0,
        "tick_time_p99_us": 500.0,
        "fault_counts": {k: int(k == "overpowered") for k in FAULT_KINDS},
        "protective_stops": 1,
        "protective_stop_s": 0.6,
        "stopped_at_end": False,
    }


def test_a_row_counts_help_requests_for_truly_occluded_bunches():
    scenario = load_scenario(
        "semi_autonomous_harvest",
        ["vineyard.bunches=[{name: hidden, occluded: true}, {name: seen}]"],
    )
    events = [
        {"time": 5.0, "kind": "help_request", "bunch": "hidden"},
        {"time": 9.0, "kind": "help_request", "bunch": "seen"},
        {"time": 20.0, "kind": "cut", "bunch": "hidden"},
    ]
    job = Job(4, "semi_autonomous_harvest", ["a=1"], {"station.wrist_ft.seed": 3})
    row = summary_row(job, scenario, _harvest_summary(), events)
    assert row["run"] == 4 and row["station.wrist_ft.seed"] == 3
    assert row["passed"] is True and row["error"] is None
    assert (row["bunches_present"], row["bunches_occluded"], row["bunches_in_box"]) == (2, 1, 2)
    assert (row["help_requests"], row["help_requests_occluded"]) == (2, 1)
    assert row["seconds_per_bunch"] == 30.0
    assert row["min_cbf_margin_self_collisions"] == 0.02
    assert row["fault_overpowered"] == 1 and row["fault_blocked"] == 0
    assert (row["ticks_optimal"], row["ticks_relaxed"], row["ticks_protective_stop"]) == (5, 90, 3)
    assert row["ticks_clamped_bounds"] == 0
    assert row["sim_wall_time_s"] == 20.0
    assert set(row) == {"run", "station.wrist_ft.seed", *RESULT_COLUMNS}


def _wrist_events() -> list[dict]:
    """Events of a harvest of four bunches: ``seen`` grasped from the head camera, ``peek``
    from the wrist camera (the retry twice: a slipped grasp), ``peek_again`` not found from any
    viewpoint (help asked twice), ``hidden`` asked for at once."""

    def transition(t, phase, bunch, **detail):
        return {"time": t, "kind": "transition", "phase": phase, "bunch": bunch, **detail}

    return [
        transition(1.0, "pre_grasp", "seen", camera="head"),
        transition(9.0, "move_to_view", "peek", camera="head", view=0),
        transition(12.0, "pre_grasp", "peek", camera="wrist", view=0),
        transition(20.0, "pre_grasp", "peek", camera="wrist", view=1),
        transition(30.0, "move_to_view", "peek_again", camera="head", view=0),
        {"time": 40.0, "kind": "help_request", "phase": "wait_help", "bunch": "peek_again"},
        {"time": 45.0, "kind": "help_request", "phase": "wait_help", "bunch": "peek_again"},
        {"time": 50.0, "kind": "help_request", "phase": "wait_help", "bunch": "hidden"},
        {"time": 55.0, "kind": "grasp", "phase": "grip", "bunch": "hidden", "camera": "wrist"},
    ]


FOUR_BUNCHES = (
    "vineyard.bunches=[{name: seen, peduncle_top: [-0.3, 0.8, 1.65]},"
    " {name: peek, peduncle_top: [0.0, 0.8, 1.65], occluded: true, hidden_from: head},"
    " {name: peek_again, peduncle_top: [0.3, 0.8, 1.65], occluded: true, hidden_from: head},"
    " {name: hidden, peduncle_top: [0.6, 0.8, 1.65], occluded: true}]"
)


def test_a_row_counts_the_wrist_cameras_finds_and_the_motion_figures():
    scenario = load_scenario("semi_autonomous_harvest", [FOUR_BUNCHES])
    summary = _harvest_summary()
    summary.update(
        largest_velocity_ratio=1.0625,
        largest_velocity_joint="left_arm_5",
        chatter_reversals_per_s=0.75,
        chatter_command="right_arm_4",
    )
    row = summary_row(Job(0, "semi_autonomous_harvest", [], {}), scenario, summary, _wrist_events())
    assert (row["bunches_present"], row["bunches_occluded"], row["bunches_head_only"]) == (4, 3, 2)
    # The wrist found peek (twice: one bunch); the grasp event's camera is no pre_grasp.
    assert row["found_by_wrist"] == 1
    assert (row["help_requests"], row["help_requests_occluded"]) == (3, 3)
    assert row["help_requests_head_only"] == 2  # peek_again, asked twice; hidden is not one
    assert row["largest_velocity_ratio"] == 1.0625 and row["largest_velocity_joint"] == "left_arm_5"
    assert row["chatter_reversals_per_s"] == 0.75 and row["chatter_command"] == "right_arm_4"
    t = table(CampaignSpec(scenario="semi_autonomous_harvest", runs=1), [row])
    assert t.column("chatter_command").to_pylist() == ["right_arm_4"]
    assert t.schema.field("found_by_wrist").type == pa.int64()


def test_a_hold_run_has_no_help_wrist_or_motion_figures():
    scenario = load_scenario("home_pose", [FOUR_BUNCHES])
    summary = {"experiment": "hold", "simulated_time_s": 1.0, "interrupted": None}
    summary["verdict"] = {"pass": True}
    row = summary_row(Job(0, "home_pose", [], {}), scenario, summary, [])
    assert (row["bunches_occluded"], row["bunches_head_only"]) == (3, 2)  # the row's layout
    for name in ("help_requests", "help_requests_head_only", "found_by_wrist"):
        assert row[name] is None, name
    for name in (
        "largest_velocity_ratio",
        "largest_velocity_joint",
        "chatter_reversals_per_s",
        "chatter_command",
    ):
        assert row[name] is None, name
    assert row["passed"] is True


def test_an_interrupted_run_fails_with_its_reason():
    scenario = load_scenario("semi_autonomous_harvest")
    summary = _harvest_summary()
    summary["interrupted"] = {"reason": "RuntimeError: boom", "at_s": 3.0}
    job = Job(0, "semi_autonomous_harvest", [], {})
    row = summary_row(job, scenario, summary, [])
    assert row["passed"] is False and row["error"] == "RuntimeError: boom"


def test_the_record_drops_a_line_cut_short_and_goes_on(tmp_path):
    path = tmp_path / "rows.jsonl"
    job = Job(0, "home_pose", ["duration=1.0"], {"station.wrist_ft.seed": 1})
    record = RunRecord(path)
    record.append(failed_row(job, "worker died: signal SIGKILL"))
    record.close()
    with open(path, "a") as f:
        f.write('{"run": 1, "pass')  # a kill in the middle of a write
    record = RunRecord(path)
    assert list(record.rows) == [0]
    record.append(failed_row(Job(2, "home_pose", [], {"station.wrist_ft.seed": 2}), "x"))
    record.close()
    lines = path.read_text().splitlines()
    assert [json.loads(line)["run"] for line in lines] == [0, 2]
    assert list(read_record(path)) == [0, 2]


def test_the_table_is_in_run_order_and_holds_only_the_runs_asked_for():
    spec = CampaignSpec(
        scenario="home_pose", runs=2, axes=[Axis(path="station.wrist_ft.seed", integers=[0, 9])]
    )
    rows = [
        failed_row(Job(r, "home_pose", [], {"station.wrist_ft.seed": r}), "x") for r in (2, 1, 0)
    ]
    t = table(spec, rows)
    assert t.column("run").to_pylist() == [0, 1]
    assert t.column("replay").to_pylist()[0] == "canopies-drake run home_pose"
    assert t.column("bunches_in_box").null_count == 2


def test_a_run_whose_scenario_fails_to_load_is_a_failed_row_with_the_reason():
    from canopies_drake.campaign.worker import run_job

    overrides = ["vineyard.random_bunches.count=40", "vineyard.random_bunches.min_spacing=0.5"]
    job = Job(5, "home_pose", overrides, {})
    result = run_job(job)
    assert result.folder is None
    row = result.row
    assert row["passed"] is False and row["error"].startswith("ConfigError: ")
    assert "cannot place 40 bunches" in row["error"]
    assert row["replay"] == (
        "canopies-drake run home_pose --set vineyard.random_bunches.count=40 "
        "--set vineyard.random_bunches.min_spacing=0.5"
    )


def test_a_bunch_behind_a_neighbours_head_level_leaf_counts_as_shaded():
    """A bunch 0.14 m beyond one hidden from the head only lies in its leaf's shadow from the
    head camera (the generator allows that: a wrist viewpoint finds it); one 0.25 m before
    it does not."""
    layout = [
        BunchConfig("before", [-0.05, 0.78, 1.62]),
        BunchConfig("hidden", [0.2, 0.78, 1.62], occluded=True, hidden_from="head"),
        BunchConfig("beyond", [0.34, 0.78, 1.62]),
    ]
    events = [
        {"kind": "help_request", "bunch": "beyond"},
        {"kind": "help_request", "bunch": "hidden"},
    ]
    columns = bunch_columns(layout, events, True, HEAD_VIEWPOINT)
    assert (columns["bunches_occluded"], columns["bunches_head_only"]) == (1, 1)
    assert columns["bunches_shaded"] == 1
    assert (columns["help_requests_shaded"], columns["help_requests_head_only"]) == (1, 1)
    assert bunch_columns(layout, events, False, HEAD_VIEWPOINT)["bunches_shaded"] == 1
    assert "help_requests_shaded" not in bunch_columns(layout, events, False, HEAD_VIEWPOINT)
