"""``canopies-drake campaign``: bad input is one line naming the argument or file, the key and
the expected form, exit status 2, and nothing created."""

import sys

import pytest
import yaml

from canopies_drake.campaign.driver import open_folder
from canopies_drake.campaign.spec import load_campaign
from canopies_drake.cli import main
from canopies_drake.config import to_yaml
from canopies_drake.scenarios import load_scenario


def _bad_spec(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "scenario": "home_pose",
                "runs": 2,
                "axes": [{"path": "station.wrist_ft.force_noise_std", "uniform": [0.2, 0.1]}],
            }
        )
    )
    return str(path)


@pytest.mark.parametrize(
    "args, message",
    [
        (["smoke"], "--out: required"),
        (
            ["smoke", "--out", "{out}", "--runs", "0"],
            "--runs: expected a positive integer, got '0'",
        ),
        (["smoke", "--out", "{out}", "--runs", "many"], "--runs: expected a positive integer"),
        (["smoke", "--out", "{out}", "--workers", "0"], "--workers: expected a positive integer"),
        (["smoke", "--out", "{out}", "--workers", "-3"], "--workers: expected a positive integer"),
        (["smoke", "--out", "{out}", "--engine", "dask"], "--engine: expected one of local, ray"),
        (["smoke", "--out", "{out}", "--address", "x:6379"], "--address: only with --engine ray"),
        (["nope", "--out", "{out}"], "unknown campaign 'nope'"),
        (["{bad}", "--out", "{out}"], "bad.yaml: axes[0].uniform: expected [lo, hi] with lo <= hi"),
    ],
)
def test_bad_input_is_one_line_and_creates_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "campaign"
    argv = [a.format(out=out, bad=_bad_spec(tmp_path)) for a in args]
    assert main(["campaign", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not out.exists()


def test_the_ray_engine_without_ray_says_to_install_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "campaign"
    assert main(["campaign", "smoke", "--out", str(out), "--engine", "ray"]) == 2
    err = capsys.readouterr().err
    assert "--engine ray needs Ray: pip install -e '.[cluster]'" in err and err.count("\n") == 1
    assert not out.exists()


def test_a_folder_of_another_campaign_is_refused_and_left_alone(tmp_path, capsys):
    out = tmp_path / "campaign"
    spec = load_campaign("smoke")
    open_folder(out, spec, to_yaml(load_scenario(spec.scenario, spec.overrides)))
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    other = tmp_path / "other.yaml"
    other.write_text((out / "campaign.yaml").read_text().replace("seed: 7", "seed: 8"))
    assert main(["campaign", str(other), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "holds another campaign (its seed differs" in err and err.count("\n") == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_folder_with_another_base_scenario_is_refused(tmp_path, capsys):
    out = tmp_path / "campaign"
    spec = load_campaign("smoke")
    open_folder(out, spec, "duration: 1.0\n")  # as if the scenario file had changed since
    assert main(["campaign", "smoke", "--out", str(out)]) == 2
    assert "holds this campaign over another base scenario" in capsys.readouterr().err


def test_an_out_that_is_not_a_campaign_folder_is_refused(tmp_path, capsys):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["campaign", "smoke", "--out", str(busy)]) == 2
    assert "not empty and not a campaign folder" in capsys.readouterr().err
    afile = tmp_path / "file"
    afile.write_text("x")
    assert main(["campaign", "smoke", "--out", str(afile)]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    assert [p.name for p in busy.iterdir()] == ["notes.txt"] and afile.read_text() == "x"
