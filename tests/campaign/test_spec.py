"""Campaign specs: every shipped spec loads, run i's draw depends only on (seed, i), the
overrides replay it exactly, and every bad spec is one line naming the file, the key and the
expected form."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from canopies_drake.campaign.spec import (
    CAMPAIGNS_DIR,
    Axis,
    CampaignSpec,
    load_campaign,
    run_overrides,
    run_parameters,
    spec_yaml,
    yaml_text,
)
from canopies_drake.config import ConfigError
from canopies_drake.scenarios import load_scenario


@pytest.mark.parametrize("path", sorted(CAMPAIGNS_DIR.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_campaign_spec_loads_and_its_first_runs_are_scenarios(path):
    spec = load_campaign(str(path))
    base = load_scenario(spec.scenario, spec.overrides)
    for run in range(3):
        params = run_parameters(spec, run)
        assert list(params) == [a.path for a in spec.axes]
        load_scenario(spec.scenario, run_overrides(spec, base, params))


def _spec(**axes) -> CampaignSpec:
    return CampaignSpec(
        scenario="home_pose",
        runs=10,
        seed=3,
        axes=[Axis(path=p, **dist) for p, dist in axes.items()],
    )


def test_a_run_draws_the_same_parameters_whatever_else_changes():
    spec = _spec(**{"station.wrist_ft.seed": {"integers": [0, 10**6]}})
    first = [run_parameters(spec, i) for i in range(5)]
    # Drawn in another order, in a spec with more runs and another axis first: the same.
    wider = _spec(
        **{
            "station.wrist_ft.force_noise_std": {"uniform": [0.0, 0.1]},
            "station.wrist_ft.seed": {"integers": [0, 10**6]},
        }
    )
    wider.runs = 1000
    for i in reversed(range(5)):
        assert (
            run_parameters(wider, i)["station.wrist_ft.seed"] == first[i]["station.wrist_ft.seed"]
        )
    assert len({p["station.wrist_ft.seed"] for p in first}) == 5  # runs differ
    other_seed = _spec(**{"station.wrist_ft.seed": {"integers": [0, 10**6]}})
    other_seed.seed = 4
    assert [run_parameters(other_seed, i) for i in range(5)] != first


def test_each_distribution_draws_its_type_in_its_range():
    spec = _spec(
        **{
            "a": {"uniform": [-1.0, 2.0]},
            "b": {"log_uniform": [1e-3, 10.0]},
            "c": {"integers": [2, 4]},
            "d": {"choice": [0.5, 1, 2.5]},
            "e": {"choice_text": ["x", "y"]},
            "f": {"log_uniform": [0.3, 0.3]},
        }
    )
    draws = [run_parameters(spec, i) for i in range(400)]
    a = np.array([d["a"] for d in draws])
    b = np.array([d["b"] for d in draws])
    assert a.min() >= -1 and a.max() <= 2 and abs(a.mean() - 0.5) < 0.15
    assert b.min() >= 1e-3 and b.max() <= 10
    assert abs(np.log10(b).mean() + 1.0) < 0.25  # uniform in the log: log10 b in [-3, 1]
    assert {d["c"] for d in draws} == {2, 3, 4} and all(type(d["c"]) is int for d in draws)
    assert {d["d"] for d in draws} == {0.5, 1, 2.5}
    assert {d["e"] for d in draws} == {"x", "y"}
    assert {d["f"] for d in draws} == {0.3}
    assert all(type(d["a"]) is float and type(d["b"]) is float for d in draws)


@pytest.mark.parametrize(
    "value, text",
    [
        (1e-9, "1.0e-09"),
        (1e20, "1.0e+20"),
        (0.1, "0.1"),
        (-0.0, "-0.0"),
        (3.0, "3.0"),
        (0.07267824417612577, "0.07267824417612577"),
        (7, "7"),
        (True, "true"),
        ("figure10_admittance", "figure10_admittance"),
        ("1e-9", "1e-9"),  # a string to YAML 1.1, as PyYAML and Drake read it
        ("true", "'true'"),
        ([0.0, 2.5e-7, 1], "[0.0, 2.5e-07, 1]"),
    ],
)
def test_values_are_written_as_yaml_that_reads_back_the_same(value, text):
    assert yaml_text(value) == text
    back = yaml.safe_load(text)
    assert back == value and type(back) is type(value)


def test_non_finite_values_are_refused():
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="finite"):
            yaml_text(value)


def test_list_element_axes_become_one_override_of_the_whole_list():
    spec = _spec(
        **{
            "station.wrist_ft.bias[2]": {"uniform": [-1.0, 1.0]},
            "station.wrist_ft.force_noise_std": {"uniform": [0.0, 0.1]},
            "station.wrist_ft.bias[4]": {"uniform": [-0.1, 0.1]},
        }
    )
    spec.overrides = ["duration=0.5"]
    base = load_scenario(spec.scenario, spec.overrides)
    params = run_parameters(spec, 0)
    overrides = run_overrides(spec, base, params)
    assert overrides[0] == "duration=0.5" and len(overrides) == 3
    assert overrides[1].startswith("station.wrist_ft.bias=[")
    scenario = load_scenario(spec.scenario, overrides)
    bias = [0.0, 0.0, params["station.wrist_ft.bias[2]"], 0.0, params["station.wrist_ft.bias[4]"]]
    assert scenario.station.wrist_ft.bias == bias + [0.0]
    assert scenario.station.wrist_ft.force_noise_std == params["station.wrist_ft.force_noise_std"]
    assert scenario.duration == 0.5


def test_the_resolved_spec_reads_back_as_the_same_spec(tmp_path):
    spec = load_campaign("smoke")
    path = tmp_path / "campaign.yaml"
    path.write_text(spec_yaml(spec))
    assert load_campaign(str(path)) == spec


def test_a_scenario_path_is_made_absolute(tmp_path, monkeypatch):
    scenario = Path("configs/scenarios/home_pose.yaml")
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({"scenario": str(scenario.resolve()), "runs": 1}))
    assert Path(load_campaign(str(spec)).scenario).is_absolute()


# --- bad specs -------------------------------------------------------------------------------

GOOD = {
    "scenario": "home_pose",
    "runs": 3,
    "seed": 1,
    "axes": [{"path": "station.wrist_ft.force_noise_std", "uniform": [0.0, 0.1]}],
}


def _axis(**kw):
    return {**GOOD, "axes": [kw]}


BAD = [
    ({**GOOD, "runs": 0}, "runs: expected a number of runs > 0, got 0"),
    ({**GOOD, "runs": -2}, "runs: expected a number of runs > 0, got -2"),
    ({**GOOD, "runs": "ten"}, "runs: expected an integer, got 'ten'"),
    ({**GOOD, "runs": 2.5}, "runs: expected an integer, got 2.5"),
    ({**GOOD, "seed": -1}, "seed: expected an integer >= 0"),
    ({**GOOD, "scenario": "nope"}, "unknown scenario 'nope'"),
    ({**GOOD, "sed": 3}, "sed: unknown key (known keys: scenario, runs, seed, overrides, axes)"),
    ({**GOOD, "overrides": ["duration=-1"]}, "duration: expected a positive time"),
    ({**GOOD, "axes": {"a": 1}}, "axes: expected a list of"),
    (
        _axis(path="station.wrist_ft.force_nois", uniform=[0.0, 1.0]),
        "axes[0].path: station.wrist_ft.force_nois: unknown key 'force_nois' (known keys: bias,",
    ),
    (_axis(path="station..x", uniform=[0.0, 1.0]), "axes[0].path: expected a dotted scenario"),
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=[0.3, 0.1]),
        "axes[0].uniform: expected [lo, hi] with lo <= hi",
    ),
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=[0.1]),
        "axes[0].uniform: expected [lo, hi]",
    ),
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=[0.0, ".nan"]),
        "axes[0].uniform: expected finite [lo, hi]",
    ),
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=[0.0, ".inf"]),
        "axes[0].uniform: expected finite [lo, hi]",
    ),
    (
        _axis(path="station.wrist_ft.force_noise_std", log_uniform=[0.0, 0.1]),
        "axes[0].log_uniform: expected 0 < lo <= hi",
    ),
    (
        _axis(path="station.wrist_ft.force_noise_std", log_uniform=[-1.0, 0.1]),
        "axes[0].log_uniform: expected 0 < lo <= hi",
    ),
    (_axis(path="station.wrist_ft.seed", integers=[5, 2]), "lo <= hi"),
    (_axis(path="station.wrist_ft.seed", integers=[0, 2.5]), "axes[0].integers[1]: expected an"),
    (_axis(path="station.wrist_ft.seed", choice=[]), "axes[0].choice: expected at least one"),
    (_axis(path="station.wrist_ft.seed", choice=[1, ".nan"]), "choice: expected finite"),
    (_axis(path="hierarchy", choice=["figure4_safety"]), "axes[0].choice[0]: expected a number"),
    (_axis(path="station.wrist_ft.seed", gaussian=[0, 1]), "axes[0].gaussian: unknown key"),
    (
        _axis(path="station.wrist_ft.seed"),
        "axes[0].path: station.wrist_ft.seed has no distribution; expected one of choice, "
        "choice_text, uniform, log_uniform, integers",
    ),
    (
        _axis(path="station.wrist_ft.seed", integers=[0, 3], uniform=[0.0, 1.0]),
        "axes[0].integers: station.wrist_ft.seed has uniform and integers; expected exactly one",
    ),
    # The scenario refuses the value: a float for an int, a negative noise, an unknown name.
    (_axis(path="station.wrist_ft.seed", uniform=[0.0, 3.0]), "expected an integer, got 0.0"),
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=[-1.0, 0.1]),
        "force_noise_std/torque_noise_std: expected >= 0",
    ),
    (
        _axis(path="perception", choice_text=["scripted", "telepathy"]),
        "axes[0] (choice_text telepathy): ",
    ),
    # 1e-9 is a string to YAML 1.1.
    (
        _axis(path="station.wrist_ft.force_noise_std", uniform=["1e-9", 0.1]),
        "axes[0].uniform[0]: expected a number, got '1e-9' (YAML reads it as a string; write it "
        "with a point: 1.0e-9)",
    ),
    (_axis(path="station.wrist_ft.bias[6]", uniform=[0.0, 1.0]), "index out of range"),
    (_axis(path="station.wrist_ft.seed[0]", uniform=[0.0, 1.0]), "[k] needs a list of numbers"),
    (_axis(path="station.nothing[0]", uniform=[0.0, 1.0]), "path: station.nothing: unknown key"),
    (
        _axis(path="station.time_step.x", uniform=[0.0, 1.0]),
        "axes[0].path: station.time_step.x: 'x' is not a field",
    ),
    (
        {
            **GOOD,
            "axes": [
                {"path": "station.wrist_ft.bias", "choice": [0]},
                {"path": "station.wrist_ft.bias[1]", "uniform": [0.0, 1.0]},
            ],
        },
        "axes[1].path: station.wrist_ft.bias[1] is already varied",
    ),
    (
        {
            **GOOD,
            "axes": [
                {"path": "station.wrist_ft.seed", "integers": [0, 1]},
                {"path": "station.wrist_ft.seed", "integers": [0, 1]},
            ],
        },
        "axes[1].path: station.wrist_ft.seed is already varied",
    ),
]


@pytest.mark.parametrize("data, message", BAD, ids=[m for _, m in BAD])
def test_a_bad_spec_is_one_line_naming_the_file_and_key(tmp_path, data, message):
    path = tmp_path / "bad.yaml"
    # .nan / .inf must reach the file as YAML's own spellings, not as quoted strings.
    path.write_text(yaml.safe_dump(data).replace("'.nan'", ".nan").replace("'.inf'", ".inf"))
    with pytest.raises(ConfigError) as info:
        load_campaign(str(path))
    text = str(info.value)
    assert message in text, text
    assert "\n" not in text
    assert text.startswith(str(path)) or "unknown scenario" in text


def test_an_unknown_campaign_name_lists_the_known_ones():
    with pytest.raises(ConfigError, match=r"unknown campaign 'nope' \(known: .*smoke"):
        load_campaign("nope")


def test_runs_from_the_command_line_must_be_positive():
    with pytest.raises(ConfigError, match="--runs: expected a number of runs > 0"):
        load_campaign("smoke", runs=0)
    assert load_campaign("smoke", runs=9).runs == 9
