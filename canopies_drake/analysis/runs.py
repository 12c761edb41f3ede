"""Run folders: load one into :class:`RunData` (see :mod:`canopies_drake.analysis`)."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from canopies_drake import config
from canopies_drake.config import REPO_ROOT

if TYPE_CHECKING:
    pass

#: The files every run folder holds (``recording.html`` is optional).
RUN_FILES = (
    "timeseries.npz",
    "events.jsonl",
    "summary.json",
    "scenario.yaml",
    "robot.yaml",
    "controller.yaml",
)


class RunDataError(ValueError):
    """A run folder or one of its files is missing or malformed; the message names the path."""


@dataclass
class RunData:
    """One run folder, loaded: time, signals and their column names, events and configs."""

    path: Path
    t: np.ndarray
    signals: dict[str, np.ndarray]
    names: dict[str, list[str]]
    events: list[dict]
    summary: dict
    scenario: dict
    robot: dict
    controller: dict

    @property
    def name(self) -> str:
        return self.path.name

    def signal(self, name: str) -> np.ndarray:
        """The logged signal ``name`` (rows at ``t``); ``RunDataError`` lists the known ones."""
        if name not in self.signals:
            raise RunDataError(
                f"{self.path / 'timeseries.npz'}: no signal {name!r} "
                f"(has: {', '.join(sorted(self.signals))})"
            )
        return self.signals[name]

    def column(self, signal: str, column: str) -> np.ndarray:
        """One named column of ``signal`` (e.g. ``column("wrench_S_left", "fz")``)."""
        names = self.names.get(signal)
        if names is None or column not in names:
            raise RunDataError(
                f"{self.path / 'timeseries.npz'}: signal {signal!r} has no column {column!r} "
                f"(columns: {names})"
            )
        return self.signal(signal)[:, names.index(column)]


# --- loading ---------------------------------------------------------------------------------


def read_yaml(path: Path) -> dict:
    """The plain data of a run's YAML file (a Drake variant's tagged value as a ``Tagged``)."""
    try:
        data = config.read_yaml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise RunDataError(f"{path}: not a readable YAML file: {e}") from None
    if not isinstance(data, dict):
        raise RunDataError(f"{path}: expected a YAML mapping, got {type(data).__name__}")
    return data


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RunDataError(f"{path}: not a readable JSON file: {e}") from None
    if not isinstance(data, dict):
        raise RunDataError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _read_jsonl(path: Path) -> list[dict]:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise RunDataError(f"{path}: not a readable text file: {e}") from None
    events = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            event = json.loads(line)
        except json.JSONDecodeError as e:
            raise RunDataError(f"{path}: line {n}: not JSON: {e.msg}") from None
        if not isinstance(event, dict):
            raise RunDataError(f"{path}: line {n}: expected a JSON object")
        events.append(event)
    return events


def _read_npz(path: Path):
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise RunDataError(f"{path}: not a readable .npz archive: {e}") from None
    if "t" not in arrays or arrays["t"].ndim != 1:
        raise RunDataError(f"{path}: expected a 1-D time array 't'")
    t = arrays.pop("t")
    names = {
        k[: -len("_names")]: [str(x) for x in v] for k, v in arrays.items() if k.endswith("_names")
    }
    signals = {k: v for k, v in arrays.items() if not k.endswith("_names")}
    for key, value in signals.items():
        if value.shape[:1] != t.shape:
            raise RunDataError(
                f"{path}: signal {key!r} has {value.shape[:1]} rows, 't' has {len(t)}"
            )
        if value.ndim == 1:
            signals[key] = value[:, None]
    for key, cols in names.items():
        if key in signals and signals[key].shape[1] != len(cols):
            raise RunDataError(
                f"{path}: {key}_names has {len(cols)} names for {signals[key].shape[1]} columns"
            )
    return t, signals, names


def load_run(path: str | os.PathLike[str]) -> RunData:
    """Loads the run folder at ``path``; a missing or malformed file raises
    :class:`RunDataError` naming it."""
    folder = Path(path)
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise RunDataError(f"run folder {folder} {what}")
    missing = [f for f in RUN_FILES if not (folder / f).is_file()]
    if missing:
        raise RunDataError(
            f"run folder {folder} is incomplete: missing {', '.join(missing)} "
            f"(a run folder holds {', '.join(RUN_FILES)})"
        )
    t, signals, names = _read_npz(folder / "timeseries.npz")
    return RunData(
        path=folder,
        t=t,
        signals=signals,
        names=names,
        events=_read_jsonl(folder / "events.jsonl"),
        summary=_read_json(folder / "summary.json"),
        scenario=read_yaml(folder / "scenario.yaml"),
        robot=read_yaml(folder / "robot.yaml"),
        controller=read_yaml(folder / "controller.yaml"),
    )


def _simulate(scenario: str, out_dir: Path, overrides: Sequence[str]) -> Path:
    from canopies_drake.runner import run  # imports Drake's systems only when a run is needed
    from canopies_drake.scenarios import load_scenario

    return run(load_scenario(scenario, list(overrides)), out_dir, record=False)


def run_from_env(
    scenario: str,
    var: str = "CANOPIES_RUN",
    out_dir: str | os.PathLike[str] = REPO_ROOT / "runs",
    overrides: Sequence[str] = (),
) -> RunData:
    """The run folder named by the environment variable ``var``; if it is unset, runs
    ``scenario`` (with ``overrides``, no recording) into a new folder under ``out_dir``."""
    path = os.environ.get(var)
    if not path:
        path = _simulate(scenario, Path(out_dir), overrides)
    return load_run(path)


def runs_from_env(
    scenarios: Sequence[str],
    var: str = "CANOPIES_RUNS",
    out_dir: str | os.PathLike[str] = REPO_ROOT / "runs",
    overrides: Sequence[str] = (),
) -> list[RunData]:
    """The run folders listed in ``var`` (separated by ``os.pathsep``, ``:`` on Linux); if it
    is unset, runs each of ``scenarios`` into a new folder under ``out_dir``."""
    value = os.environ.get(var, "")
    paths = [p for p in value.split(os.pathsep) if p.strip()]
    if not paths:
        paths = [_simulate(s, Path(out_dir), overrides) for s in scenarios]
    return [load_run(p.strip() if isinstance(p, str) else p) for p in paths]
