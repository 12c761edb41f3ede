"""The campaign report: Wilson intervals, axis bins, the text of a campaign folder's report,
``canopies-drake report`` on campaign and other folders, and ``analysis.load_campaign``."""

import json
import math
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest
import yaml

from canopies_drake.analysis import (
    RunDataError,
    campaign_from_env,
    campaign_spec,
    load_campaign,
    matching_spec,
    recorded_runs,
)
from canopies_drake.campaign.report import (
    AxisInfo,
    axis_bins,
    distribution,
    failures,
    format_report,
    motion,
    overall_rates,
    rates_by_axis,
    wilson_interval,
    wrist_retry,
)
from canopies_drake.campaign.results import RESULT_COLUMNS, empty_row, table, write_table
from canopies_drake.campaign.spec import Axis, CampaignSpec, spec_yaml
from canopies_drake.cli import main

Z95 = 1.959963984540054  # the standard normal's 97.5th percentile


def _wilson_closed_form(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's interval in its other usual form:
    (k + z²/2 ± z sqrt(k (n - k) / n + z²/4)) / (n + z²)."""
    centre, half = k + z * z / 2, z * math.sqrt(k * (n - k) / n + z * z / 4)
    return (centre - half) / (n + z * z), (centre + half) / (n + z * z)


# --- the Wilson interval -----------------------------------------------------------------------


@pytest.mark.parametrize(
    "k, n, expected",
    [
        (0, 10, (0.0, 0.2775)),  # z²/(n + z²) above
        (5, 10, (0.2366, 0.7634)),
        (10, 10, (0.7225, 1.0)),  # n/(n + z²) below
        (1, 20, (0.0089, 0.2361)),
        (95, 100, (0.8882, 0.9785)),
    ],
)
def test_wilson_interval_matches_published_values_and_the_closed_form(k, n, expected):
    low, high = wilson_interval(k, n)
    assert (low, high) == pytest.approx(expected, abs=1e-4)
    assert (low, high) == pytest.approx(_wilson_closed_form(k, n), abs=1e-12)
    assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_interval_ends_are_exact_at_none_and_all():
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == 1.0
    assert wilson_interval(0, 10)[1] == pytest.approx(Z95**2 / (10 + Z95**2), abs=1e-12)
    assert wilson_interval(10, 10)[0] == pytest.approx(10 / (10 + Z95**2), abs=1e-12)
    assert wilson_interval(0, 0) == (0.0, 1.0)  # no runs: nothing known


def test_wilson_interval_narrows_with_more_runs_and_widens_with_confidence():
    widths = [np.subtract(*wilson_interval(n // 2, n)[::-1]) for n in (10, 100, 1000)]
    assert widths[0] > widths[1] > widths[2]
    assert np.subtract(*wilson_interval(5, 10, 0.99)[::-1]) > widths[0]


@pytest.mark.parametrize("k, n", [(-1, 10), (11, 10), (0, -1)])
def test_wilson_interval_refuses_impossible_counts(k, n):
    with pytest.raises(ValueError, match="expected 0 <= successes <= n"):
        wilson_interval(k, n)


# --- bins --------------------------------------------------------------------------------------


def test_a_uniform_axis_is_cut_at_its_quartiles_the_last_bin_closed():
    values = [float(v) for v in range(100)]
    bins = axis_bins(values, AxisInfo("x", "uniform"))
    assert [int(b.mask.sum()) for b in bins] == [25, 25, 25, 25]
    assert [b.label for b in bins] == ["[0, 24.8)", "[24.8, 49.5)", "[49.5, 74.2)", "[74.2, 99]"]
    masks = np.array([b.mask for b in bins])
    assert (masks.sum(axis=0) == 1).all()  # every row in exactly one bin
    assert bins[0].value == pytest.approx(12.0) and bins[-1].value == pytest.approx(87.0)


def test_an_integers_axis_has_integer_edges_and_ties_merge_bins():
    bins = axis_bins(list(range(1000)), AxisInfo("seed", "integers"))
    assert [b.label for b in bins] == ["[0, 250)", "[250, 500)", "[500, 750)", "[750, 999]"]
    assert [int(b.mask.sum()) for b in bins] == [250, 250, 250, 250]
    # 60 zeros and 1..40: the quartiles are 0, 0, 0, 15.25 (up to 16), 40; two bins are left.
    tied = axis_bins([0] * 60 + list(range(1, 41)), AxisInfo("seed", "integers"))
    assert [(b.label, int(b.mask.sum())) for b in tied] == [("[0, 16)", 75), ("[16, 40]", 25)]


def test_choices_have_one_bin_per_value_in_the_spec_order():
    values = ["b", "a", "b", None, "c"]
    bins = axis_bins(values, AxisInfo("h", "choice_text", ["c", "b", "a"]))
    assert [(b.label, int(b.mask.sum())) for b in bins] == [("c", 1), ("b", 2), ("a", 1)]
    numbers = axis_bins([0.5, 1.0, 0.5, 0.75, 1.0, 0.5], AxisInfo("v", "choice", [0.5, 0.75, 1]))
    assert [(b.value, int(b.mask.sum())) for b in numbers] == [(0.5, 3), (0.75, 1), (1.0, 2)]


def test_numbers_with_few_values_are_per_value_and_nulls_in_no_bin():
    bins = axis_bins([0.1, 0.2, None, 0.1], AxisInfo("x", "uniform"))
    assert [(b.label, int(b.mask.sum())) for b in bins] == [("0.1", 2), ("0.2", 1)]
    unknown_kind = axis_bins([float(v) for v in range(10)] + [None], AxisInfo("x"))
    assert sum(int(b.mask.sum()) for b in unknown_kind) == 10 and len(unknown_kind) == 4


def test_distribution_percentiles_and_the_count_below_a_threshold():
    d = distribution(np.array([np.nan, -0.002, 0.0, 0.01, 0.02, 0.03]), threshold=-1e-3)
    assert (d.n, d.missing, d.min, d.max, d.below) == (5, 1, -0.002, 0.03, 1)
    assert d.median == 0.01 and d.p1 == pytest.approx(-0.002 + 0.04 * 0.002)
    empty = distribution(np.array([np.nan]))
    assert empty.n == 0 and math.isnan(empty.median) and empty.below is None


# --- a synthetic campaign with the real schema ---------------------------------------------------


SPEC = CampaignSpec(
    scenario="random_row_harvest",
    runs=48,
    seed=3,
    overrides=["perception=scripted"],
    axes=[
        Axis(path="vineyard.random_bunches.occluded_probability", uniform=[0.0, 0.6]),
        Axis(path="station.wrist_ft.force_noise_std", log_uniform=[0.01, 0.3]),
        Axis(path="velocity_scale", choice=[0.5, 1.0]),
        Axis(path="hierarchy", choice_text=["figure10_admittance", "figure11_admittance_posture"]),
    ],
)


def synthetic_rows(runs: int = 40) -> list[dict]:
    """Rows as the workers write them (:func:`empty_row`, every result column), with a known
    outcome: runs 0-9 leave a bunch (not finished), run 5 and 17 end with an error, runs 20 and
    21 breach the walls by 2 mm (with an overpowered fault and a stop), the rest pass."""
    rng = np.random.default_rng(0)
    rows = []
    for i in range(runs):
        occluded = int(i % 3 == 0)
        row = empty_row(
            i,
            {
                "vineyard.random_bunches.occluded_probability": 0.6 * i / runs,
                "station.wrist_ft.force_noise_std": 0.01 * 30 ** (i / runs),
                "velocity_scale": (0.5, 1.0)[i % 2],
                "hierarchy": ("figure10_admittance", "figure11_admittance_posture")[i % 2],
            },
        )
        error = {5: "RuntimeError: solver\nblew up", 17: "worker died: signal SIGABRT"}.get(i)
        if error and i == 17:
            row.update(passed=False, error=error)
        else:
            breach = i in (20, 21)
            finished = i >= 10
            row.update(
                passed=finished and not breach and not error,
                error=error,
                bunches_present=3,
                bunches_occluded=occluded,
                bunches_in_box=3 if finished else 2,
                all_bunches_in_box=finished,
                finished=finished,
                safety_respected=not breach,
                no_faults=not breach,
                help_sequence_ok=True,
                help_requests=occluded + int(i % 10 == 1),  # run 1, 11, ...: a false alarm
                help_requests_occluded=occluded,
                seconds_per_bunch=20.0 + float(rng.uniform(0, 10)),
                min_cbf_margin_joint_limits=0.1 + 0.001 * i,
                min_cbf_margin_self_collisions=0.05 - 0.0005 * i,
                min_cbf_margin_virtual_walls=-0.002 if breach else 0.3,
                largest_limit_excess=0.0,
                protective_stops=int(breach),
                protective_stop_s=0.6 * breach,
                stopped_at_end=False,
                simulated_time_s=60.0,
            )
            for kind in ("non_finite_input", "overpowered", "blocked"):
                row[f"fault_{kind}"] = int(breach and kind == "overpowered")
        row["replay"] = f"canopies-drake run random_row_harvest --set run={i}"
        row["run_folder"] = None if row["passed"] or i == 17 else f"runs/{i:06d}"
        rows.append(row)
    return rows


def write_campaign(folder, runs: int = 40):
    """A campaign folder as the driver leaves it: campaign.yaml, rows.jsonl, results.parquet."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "campaign.yaml").write_text(spec_yaml(SPEC))
    rows = synthetic_rows(runs)
    (folder / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    write_table(SPEC, rows, folder / "results.parquet")
    return folder


@pytest.fixture
def campaign(tmp_path):
    return write_campaign(tmp_path / "campaign")


def test_load_campaign_reads_the_table_with_the_schema_of_results_py(campaign):
    table = load_campaign(campaign)
    assert isinstance(table, pa.Table) and table.num_rows == 40
    axes = [a.path for a in SPEC.axes]
    assert table.column_names == ["run", *axes, *RESULT_COLUMNS]
    assert table.schema.field("hierarchy").type == pa.string()
    assert table.column("passed").to_pylist()[:11] == [False] * 10 + [True]
    assert campaign_spec(campaign)["runs"] == 48 and recorded_runs(campaign) == 40


def _folder_without_results(parent, case: str):
    folder = parent / case
    if case == "missing":
        return folder
    folder.mkdir()
    if case == "started":  # a first session still running: campaign.yaml and rows, no table
        (folder / "campaign.yaml").write_text(spec_yaml(SPEC))
        (folder / "rows.jsonl").write_text('{"run": 0}\n{"run": 1}\n{"run"')
    elif case == "corrupt":
        (folder / "results.parquet").write_text("not parquet")
    return folder


@pytest.mark.parametrize(
    "case, message",
    [
        ("missing", "campaign folder {folder} does not exist"),
        ("empty", "{folder} is not a campaign folder: no results.parquet"),
        (
            "started",
            "campaign folder {folder} has no results.parquet yet: the table is written when a "
            "session ends (rows.jsonl records 2 runs",
        ),
        ("corrupt", "{folder}/results.parquet: not a readable parquet file"),
    ],
)
def test_load_campaign_of_a_folder_without_results_names_it(tmp_path, case, message):
    folder = _folder_without_results(tmp_path, case)
    with pytest.raises(RunDataError) as info:
        load_campaign(folder)
    assert message.format(folder=folder) in str(info.value) and "\n" not in str(info.value)


def test_rates_count_help_requests_per_bunch_and_per_unoccluded_bunch(campaign):
    table = load_campaign(campaign)
    total = overall_rates(table)
    assert (total.runs, total.passed) == (40, 27)  # 30 finished, less runs 17, 20, 21
    assert (total.pass_low, total.pass_high) == wilson_interval(27, 40)
    # Run 17 died: no counts. 39 runs of 3 bunches; 13 runs with an occluded one (i % 3 == 0,
    # but 17 is not among them) and false alarms in runs 1, 11, 21, 31.
    assert (total.bunches, total.help_requests) == (117, 14 + 4)
    assert (total.unoccluded_bunches, total.unoccluded_help_requests) == (117 - 14, 4)
    by_axis = rates_by_axis(table, campaign_spec(campaign))
    assert list(by_axis) == [a.path for a in SPEC.axes]
    hierarchy = by_axis["hierarchy"]
    assert [r.label for r in hierarchy] == ["figure10_admittance", "figure11_admittance_posture"]
    assert sum(r.runs for r in hierarchy) == 40 and sum(r.passed for r in hierarchy) == 27
    noise = by_axis["station.wrist_ft.force_noise_std"]
    assert [r.runs for r in noise] == [10, 10, 10, 10]
    assert [r.passed for r in noise] == [0, 9, 8, 10]  # 5 and 17; 20 and 21 in the third


def test_failures_give_the_reason_the_replay_and_the_folder(campaign):
    fails = failures(load_campaign(campaign))
    assert [f.run for f in fails] == [*range(10), 17, 20, 21]
    by_run = {f.run: f for f in fails}
    assert by_run[0].reason == "not all bunches in box, not finished" and not by_run[0].error
    assert by_run[5].error and by_run[5].reason.startswith("RuntimeError: solver")
    assert by_run[17].reason == "worker died: signal SIGABRT" and by_run[17].run_folder is None
    assert by_run[20].reason == "safety not respected, faults"
    assert by_run[20].replay == "canopies-drake run random_row_harvest --set run=20"
    assert by_run[20].run_folder == "runs/000020"


def _block(lines: list[str], title: str) -> list[str]:
    start = next(i for i, line in enumerate(lines) if line.startswith(title))
    end = next((i for i in range(start + 1, len(lines)) if not lines[i]), len(lines))
    return lines[start + 1 : end]


def test_the_report_text_of_a_synthetic_campaign(campaign):
    text = format_report(
        load_campaign(campaign),
        campaign_spec(campaign),
        folder=str(campaign),
        spec_name="synthetic",
        recorded=44,
        max_failures=5,
    )
    lines = text.splitlines()
    assert lines[0] == f"campaign {campaign}"
    assert "  spec      synthetic" in lines
    assert "  scenario  random_row_harvest (seed 3, --set perception=scripted)" in lines
    assert "  runs      40 of 48 done, 13 failed (2 with an error)" in lines
    assert any(line.strip().startswith("rows.jsonl records 44") for line in lines)
    low, high = wilson_interval(27, 40)
    assert (
        f"passed 27 of 40 runs = 67.5 %, 95 % Wilson interval "
        f"[{100 * low:.1f}, {100 * high:.1f}] %" in lines
    )
    assert "help requests 0.154 per bunch (18 for 117 bunches)" in text
    assert "for unoccluded bunches 0.039 per bunch (4 for 103)" in text
    assert "  hierarchy  (choice_text, per value)" in lines
    assert "  station.wrist_ft.force_noise_std  (log_uniform, quantile bins)" in lines
    # Aligned: every line of a table block is as long as its header (right-aligned numbers).
    margins = _block(lines, "smallest CBF margin per run")
    assert len({len(line) for line in margins}) == 1
    assert margins[0].split() == ["task", "runs", "min", "p1", "median", "below", "-1", "mm"]
    walls = next(line.split() for line in margins if "virtual_walls" in line)
    assert walls == ["virtual_walls", "39", "-2.00", "-2.00", "300.00", "2"]
    assert _block(lines, "seconds per bunch")[0].split() == [
        "runs",
        "min",
        "p10",
        "median",
        "p90",
        "max",
    ]
    assert "faults: 2 onsets in 2 runs" in lines and "  overpowered       2     2" in lines
    assert "protective stops: 2 in 2 runs, 1.2 s stopped, 0 runs ended stopped" in lines
    # Failures: the two with an error first, bounded, the rest counted; one line each.
    fails = _block(lines, "failures (13; those with an error first)")
    listed = [line.split()[0] for line in fails if line.startswith("  0")]
    assert listed == ["000005", "000017", "000000", "000001", "000002"]
    assert "RuntimeError: solver blew up" in text  # the message's lines joined
    assert "          canopies-drake run random_row_harvest --set run=17" in fails
    assert fails[-1] == "  ... and 8 more (the rows with passed = false in results.parquet)"


def test_the_report_of_a_campaign_without_failures_or_harvests(tmp_path):
    rows = [r for r in synthetic_rows() if r["passed"]]
    for r in rows:  # as a hold scenario's rows: no harvest figures
        r.update(seconds_per_bunch=None, help_requests=None, help_requests_occluded=None)
    table = pa.Table.from_pylist(rows)
    text = format_report(table)  # no spec: axes from the columns, kinds guessed
    assert text.startswith("campaign\n  runs  27 done, 0 failed (0 with an error)")
    assert "help requests: none counted (no harvest run of a row with bunches)" in text
    assert "  hierarchy  (per value)" in text
    assert "  no run put a bunch in the box" in text
    assert text.endswith("failures: none")


# --- motion and the wrist camera ------------------------------------------------------------

#: Per run, the largest joint speed over its limit: sorted, 0.5, 0.8 x 8, 0.9, 1.0, 1.02 x 5,
#: 1.04, 1.06, 1.1, 1.2; median (0.9 + 1.0) / 2, p99 at 0.99 x 19 = 18.81: 1.1 + 0.81 x 0.1.
VELOCITY_RATIOS = [0.8] * 8 + [1.02] * 5 + [0.5, 0.9, 1.0, 1.04, 1.06, 1.1, 1.2]
#: Chatter [reversals/s]: 0.5 but runs 3, 7 and 12; the two worst (10 % of 20) are torso_lift
#: while left_arm_1 is the most frequent command overall.
CHATTER = {3: (2.0, "right_arm_2"), 7: (3.5, "torso_lift"), 12: (2.5, "torso_lift")}
MOTION_COLUMNS = (
    "largest_velocity_ratio",
    "largest_velocity_joint",
    "chatter_reversals_per_s",
    "chatter_command",
    "bunches_head_only",
    "found_by_wrist",
    "help_requests_head_only",
)


def motion_table() -> pa.Table:
    """20 harvest runs with motion and wrist figures, then run 20 that died (all null). Run i
    has i % 3 head-only bunches (19 in all); the wrist camera finds one if there are any (13)
    and the second needs help (6 requests)."""
    rows = []
    for i in range(20):
        row = empty_row(i, {})
        chatter, command = CHATTER.get(i, (0.5, "left_arm_1"))
        head_only = i % 3
        row.update(
            passed=True,
            bunches_present=3,
            bunches_occluded=head_only,
            bunches_head_only=head_only,
            found_by_wrist=min(head_only, 1),
            help_requests=head_only - min(head_only, 1),
            help_requests_occluded=head_only - min(head_only, 1),
            help_requests_head_only=head_only - min(head_only, 1),
            largest_velocity_ratio=VELOCITY_RATIOS[i],
            largest_velocity_joint="right_arm_7" if i == 19 else "torso_lift",
            chatter_reversals_per_s=chatter,
            chatter_command=command,
        )
        rows.append(row)
    rows.append({**empty_row(20, {}), "passed": False, "error": "worker died: signal SIGKILL"})
    return table(CampaignSpec(scenario="random_row_harvest", runs=21), rows)


def test_motion_figures_count_the_runs_past_the_target_and_the_worst_runs_command():
    m = motion(motion_table())
    v = m.velocity_ratio
    assert (v.n, v.missing, v.min, v.max, v.above) == (20, 1, 0.5, 1.2, 3)  # 1.06, 1.1, 1.2
    assert v.median == pytest.approx(0.95) and v.p99 == pytest.approx(1.181)
    c = m.chatter
    assert (c.n, c.median, c.max) == (20, 0.5, 3.5)
    assert c.p99 == pytest.approx(2.5 + 0.81 * 1.0)
    assert (m.worst_runs, m.worst_command, m.worst_command_runs) == (2, "torso_lift", 2)
    assert (m.fastest_run, m.fastest_joint) == (19, "right_arm_7")  # the 1.2
    # The worst 3 of 20 (ceil(2.4)) add run 3's right_arm_2; the worst 10 add left_arm_1 x 7.
    assert motion(motion_table(), worst_share=0.12).worst_command_runs == 2
    assert motion(motion_table(), worst_share=0.5).worst_command == "left_arm_1"


def test_the_worst_runs_tie_goes_to_the_worse_runs_command():
    rows = [
        {**empty_row(0, {}), "chatter_reversals_per_s": 1.0, "chatter_command": "torso_yaw"},
        {**empty_row(1, {}), "chatter_reversals_per_s": 2.0, "chatter_command": "base_v"},
    ]
    m = motion(table(CampaignSpec(scenario="home_pose", runs=2), rows), worst_share=1.0)
    assert (m.worst_runs, m.worst_command, m.worst_command_runs) == (2, "base_v", 1)


def test_wrist_retries_sum_over_the_runs_that_count_them():
    w = wrist_retry(motion_table())
    assert (w.runs, w.head_only, w.found_by_wrist, w.help_requests_head_only) == (20, 19, 13, 6)


def test_the_wrist_line_adds_the_shaded_bunches_where_runs_count_them():
    t = motion_table()
    shaded = [1 if i % 4 == 0 else 0 for i in range(20)] + [None]  # runs 0, 4, ..., 16
    helps = [1 if i == 8 else 0 for i in range(20)] + [None]
    for name, values in (("bunches_shaded", shaded), ("help_requests_shaded", helps)):
        t = t.set_column(t.column_names.index(name), name, pa.array(values, pa.int64()))
    w = wrist_retry(t)
    assert (w.shaded_runs, w.shaded, w.help_requests_shaded) == (20, 5, 1)
    assert (
        "wrist retry: 19 bunches hidden from the head camera only (20 runs), 13 found by the "
        "wrist camera, 6 help requests for them; 5 unoccluded bunches hidden from it by a "
        "neighbour's leaf (20 runs), 1 help requests for them" in format_report(t).splitlines()
    )


def test_the_report_prints_the_motion_and_the_wrist_retries():
    lines = format_report(motion_table()).splitlines()
    assert (
        "wrist retry: 19 bunches hidden from the head camera only (20 runs), 13 found by the "
        "wrist camera, 6 help requests for them" in lines
    )
    speed = _block(lines, "motion: largest measured joint speed over its velocity limit")
    assert speed[0].split() == ["runs", "min", "median", "p99", "max", "above", "1.05", "fastest"]
    assert speed[1].split() == ["20", "0.500", "0.950", "1.181", "1.200", "3", "run", "19"] + [
        "(right_arm_7)"
    ]
    assert speed[0].index("fastest") == speed[1].index("run 19")  # aligned
    chatter = _block(lines, "motion: command chatter per run")
    assert chatter[0].split()[:4] == ["runs", "median", "p99", "max"]
    assert chatter[1].split() == ["20", "0.50", "3.31", "3.50", "torso_lift", "(2", "of", "2)"]


def test_a_table_from_before_the_motion_columns_still_reports():
    old = motion_table().drop_columns(list(MOTION_COLUMNS))
    text = format_report(old)
    assert "wrist retry: not counted (no harvest run with the wrist columns)" in text
    assert "motion: no run has motion figures (no harvest or lab run, or an older table)" in text
    assert "passed 20 of 21 runs" in text and "failures (1; those with an error first)" in text
    m = motion(old)
    assert m.velocity_ratio.n == 0 and m.worst_command is None and math.isnan(m.chatter.max)
    assert m.fastest_run is None and m.fastest_joint is None
    assert wrist_retry(old).runs == 0


# --- the command line --------------------------------------------------------------------------


def test_report_of_a_campaign_folder(campaign, capsys):
    assert main(["report", str(campaign)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"campaign {campaign}\n")
    assert "spec      (matches no file of configs/campaigns/)" in out
    assert "passed 27 of 40 runs" in out and "failures (13; those with an error first)" in out
    assert f"canopies-drake report {campaign}/FOLDER" in out


def test_report_of_a_folder_that_is_neither_is_one_line(tmp_path, capsys):
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "README.txt").write_text("hello")
    assert main(["report", str(folder)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1
    assert f"{folder} is neither a run folder nor a campaign folder" in captured.err


def test_report_of_a_campaign_without_its_table_is_one_line(tmp_path, capsys):
    folder = tmp_path / "c"
    folder.mkdir()
    (folder / "campaign.yaml").write_text(spec_yaml(SPEC))
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "has no results.parquet yet" in err and err.count("\n") == 1


def test_report_into_a_closed_pipe_is_not_an_error(campaign):
    """``report DIR | head -1``: the reader is gone before the report is written."""
    process = subprocess.Popen(
        [sys.executable, "-m", "canopies_drake.cli", "report", str(campaign)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    process.stdout.close()  # nobody reads: the first write fails with EPIPE
    _, err = process.communicate(timeout=300)
    assert process.returncode == 0 and b"BrokenPipeError" not in err and err == b"", err


def test_report_piped_to_head_prints_its_first_line(campaign):
    out = subprocess.run(
        f"{sys.executable} -m canopies_drake.cli report {campaign} | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.stdout == f"campaign {campaign}\n" and out.stderr == ""


def test_the_smoke_spec_is_recognised_by_its_contents():
    from canopies_drake.campaign.spec import load_campaign as load_spec

    resolved = spec_yaml(load_spec("smoke", runs=2))
    assert matching_spec(yaml.safe_load(resolved)) == "smoke"
    assert matching_spec(yaml.safe_load(resolved.replace("seed: 7", "seed: 8"))) is None


@pytest.mark.slow
def test_the_report_of_a_real_smoke_campaign(tmp_path, monkeypatch, capsys):
    """campaign_from_env without CANOPIES_CAMPAIGN runs the smoke spec, as the notebook does."""
    monkeypatch.delenv("CANOPIES_CAMPAIGN", raising=False)
    folder = campaign_from_env("smoke", out_dir=tmp_path, workers=2)
    assert folder == tmp_path / "smoke"
    assert main(["report", str(folder)]) == 0
    out = capsys.readouterr().out
    assert "  spec      smoke (matches configs/campaigns/smoke.yaml)" in out
    assert "  runs      4 of 4 done, 4 failed (0 with an error)" in out  # stopped at 2 s
    assert "passed 0 of 4 runs = 0.0 %, 95 % Wilson interval [0.0, 49.0] %" in out
    assert "000003  runs/000003  not all bunches in box, not finished" in out
    # The motion figures reach the table from each run's summary.json: every run has them.
    speed = _block(out.splitlines(), "motion: largest measured joint speed")
    assert speed[1].split()[0] == "4" and 0.0 < float(speed[1].split()[4]) < 2.0
    assert "wrist retry: " in out and " bunches hidden from the head camera only (4 runs), " in out
    assert main(["report", str(folder / "runs" / "000000")]) == 0  # a failure's own folder
    assert capsys.readouterr().out.startswith("000000: FAIL")
