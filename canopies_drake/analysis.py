"""Run folders for notebooks: load one, slice its signals as Section 6's figures do, draw them.

    from canopies_drake import analysis as an
    run = an.load_run("runs/semi")
    an.plot_wrench(run)           # Fig. 12a / 18 top: interaction wrench, guided phase in cyan
    an.plot_joints(run)           # Fig. 16 / 18 middle: normalized joints against ±1
    an.plot_tool_tracking(run)    # Fig. 16 / 18 bottom: tool x, y, z actual vs desired
    an.plot_distances(run)        # Fig. 7 / 9: safety distances against their thresholds
    print(an.format_verdict(run))

A run folder (:mod:`canopies_drake.runner`) holds ``timeseries.npz`` (``t``, one array per
signal, ``<signal>_names`` column names where known), ``events.jsonl``, ``summary.json``,
``scenario.yaml``, ``robot.yaml`` and ``controller.yaml``. Everything here reads only those
files (plain YAML and JSON, no typed configs), so a folder from an older or newer run still
loads; anything missing or malformed raises :class:`RunDataError` naming the file.

The controller logs CBF values ``h = sigma - sigma_min`` (m; rad or m for joint limits), so a
safety distance is ``h + threshold``. The folder does not name the ``cbf_values`` columns; their
layout is rebuilt from the run's hierarchy, robot and controller files in the order
:mod:`canopies_drake.hqp.hierarchy` stacks them (tasks in level order; joint limits in command
order, self-collision rows pair by pair with box obstacles last, virtual-wall rows wall by
wall) and checked against the number of columns.

Campaign folders (``canopies-drake campaign SPEC --out DIR``) load as one ``pyarrow.Table``,
one row per run (``table.to_pandas()`` for pandas users):

    table = an.load_campaign("campaigns/field")
    print(an.format_campaign("campaigns/field"))          # what `canopies-drake report` prints
    an.plot_campaign_rates(table, an.campaign_spec("campaigns/field"))   # per axis bin
    an.plot_campaign_margins(table)                      # per CBF task, against -1 mm
    an.plot_seconds_per_bunch(table)

The statistics behind them are :mod:`canopies_drake.campaign.report`'s.

Plot functions draw on new figures (``matplotlib.figure.Figure``, no pyplot state, so they
work under any backend, Agg included) or on the ``axes`` given, and return the figure.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from canopies_drake.config import CONFIGS_DIR, REPO_ROOT, read_yaml
from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS, SIDES

if TYPE_CHECKING:
    import pyarrow as pa

#: The files every run folder holds (``recording.html`` is optional).
RUN_FILES = (
    "timeseries.npz",
    "events.jsonl",
    "summary.json",
    "scenario.yaml",
    "robot.yaml",
    "controller.yaml",
)
CBF_TASKS = ("joint_limits", "self_collisions", "virtual_walls")
GUIDED_COLOR = "cyan"
LIMIT_STYLE = {"color": "red", "linestyle": "--", "linewidth": 1.0}
#: Line styles of the paper: torso solid, left arm dotted, right arm dot-dashed.
PART_STYLE = {"torso": "-", "left": ":", "right": "-."}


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


def _read_yaml(path: Path) -> dict:
    """The plain data of a run's YAML file (a Drake variant's tagged value as a ``Tagged``)."""
    try:
        data = read_yaml(path.read_text(encoding="utf-8"))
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
        scenario=_read_yaml(folder / "scenario.yaml"),
        robot=_read_yaml(folder / "robot.yaml"),
        controller=_read_yaml(folder / "controller.yaml"),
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


# --- what happened ---------------------------------------------------------------------------


def _sides(side: str | None) -> tuple[str, ...]:
    if side in (None, "both"):
        return SIDES
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, 'both' or None, got {side!r}")
    return (side,)


def _intervals_from_mask(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(float(t[s]), float(t[min(e, len(t) - 1)])) for s, e in zip(starts, ends, strict=True)]


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    return merged


def guided_intervals(
    run: RunData, side: str | None = None, source: str = "auto"
) -> list[tuple[float, float]]:
    """[(t_start, t_end)] while ``side``'s arm (either arm for ``None``) was hand-guided.

    ``source="mode"`` reads the ``mode`` signal the controller received (1 guided); ``"events"``
    pairs the FSM's ``transition`` to ``guided`` with the next ``guided_end`` of the same arm
    (a phase still open at the end of the run ends at the last sample); ``"auto"`` uses the mode
    signal when the run logged it, else the events.
    """
    sides = _sides(side)
    if source not in ("auto", "mode", "events"):
        raise ValueError(f"source must be auto, mode or events, got {source!r}")
    if source == "mode" or (source == "auto" and "mode" in run.signals):
        mode = run.signal("mode")
        cols = run.names.get("mode", list(SIDES))
        mask = np.zeros(len(run.t), bool)
        for s in sides:
            mask |= mode[:, cols.index(s)] > 0.5
        return _intervals_from_mask(run.t, mask)
    end = float(run.t[-1]) if len(run.t) else 0.0
    open_at: dict[str, float] = {}
    intervals = []
    for e in run.events:
        s = e.get("side")
        if s not in sides:
            continue
        if e.get("kind") == "transition" and e.get("phase") == "guided":
            open_at.setdefault(s, float(e["time"]))
        elif e.get("kind") == "guided_end" and s in open_at:
            intervals.append((open_at.pop(s), float(e["time"])))
    intervals += [(t0, end) for t0 in open_at.values()]
    return _merge(intervals)


def active_side(run: RunData) -> str:
    """The arm the run is about: the FSM's harvesting arm, else a guided or pushed arm, else the
    arm whose tool moved most."""
    for e in run.events:
        if e.get("bunch") and e.get("side") in SIDES:
            return e["side"]
    lab = run.scenario.get("lab") or {}
    for s in list(lab.get("guided") or []) + [p.get("side") for p in lab.get("pushes") or []]:
        if s in SIDES:
            return s
    for s in SIDES:
        if guided_intervals(run, s):
            return s
    motion = {
        s: float(np.ptp(run.signals[f"pose_measured_{s}"][:, :3], axis=0).max())
        for s in SIDES
        if f"pose_measured_{s}" in run.signals and len(run.t)
    }
    return max(motion, key=motion.get) if motion else "right"


@dataclass
class NormalizedJoints:
    """Torso and arm joints scaled so that their limits are ±1: ``2 (x - lo) / (hi - lo) - 1``.

    ``velocity`` is the measured joint velocity, ``velocity_command`` the controller's command
    (``None`` if not logged), both against the robot's velocity limits times the scenario's
    ``velocity_scale`` (the limits the controller enforced).
    """

    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    velocity_command: np.ndarray | None


def _normalize(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return 2.0 * (x - lo) / (hi - lo) - 1.0


def normalized_joints(run: RunData) -> NormalizedJoints:
    """Joint positions and velocities of the torso and both arms normalized to [-1, 1] against
    the limits in the run's ``robot.yaml``; see :class:`NormalizedJoints`."""
    joints = run.robot.get("joints")
    if not joints:
        raise RunDataError(f"{run.path / 'robot.yaml'}: no 'joints' list of limits")
    try:
        names = [j["name"] for j in joints]
        q_lo, q_hi = (np.array([j["position"][i] for j in joints], float) for i in (0, 1))
        v_lo, v_hi = (np.array([j["velocity"][i] for j in joints], float) for i in (0, 1))
    except (KeyError, IndexError, TypeError) as e:
        raise RunDataError(
            f"{run.path / 'robot.yaml'}: joints: expected name, position [lo, hi] and "
            f"velocity [lo, hi] per joint ({e!r})"
        ) from None
    scale = float(run.scenario.get("velocity_scale", 1.0))
    v_lo, v_hi = v_lo * scale, v_hi * scale

    def columns(signal: str, default: Sequence[str]) -> np.ndarray | None:
        if signal not in run.signals:
            return None
        order = run.names.get(signal, list(default))
        missing = [n for n in names if n not in order]
        if missing:
            raise RunDataError(f"{run.path / 'timeseries.npz'}: {signal} has no {missing}")
        return run.signals[signal][:, [order.index(n) for n in names]]

    q = columns("joint_position_measured", MEASURED_JOINTS)
    v = columns("joint_velocity_measured", MEASURED_JOINTS)
    if q is None or v is None:
        raise RunDataError(
            f"{run.path / 'timeseries.npz'}: needs joint_position_measured and "
            "joint_velocity_measured"
        )
    u = columns("joint_velocity_command", COMMANDED_VELOCITIES)
    return NormalizedJoints(
        names,
        _normalize(q, q_lo, q_hi),
        _normalize(v, v_lo, v_hi),
        None if u is None else _normalize(u, v_lo, v_hi),
    )


def joint_drift(run: RunData, side: str | None = None) -> np.ndarray:
    """‖q(t) − q(0)‖ (rad) of the arm joints of ``side`` (both for ``None``): how far the
    internal configuration has wandered from where it started (Figs. 12c–13c)."""
    order = run.names.get("joint_position_measured", list(MEASURED_JOINTS))
    cols = [order.index(f"{s}_arm_{i}") for s in _sides(side) for i in range(1, 8)]
    q = run.signal("joint_position_measured")[:, cols]
    return np.linalg.norm(q - q[:1], axis=1)


def tool_error(run: RunData, side: str, reference: str = "desired") -> np.ndarray:
    """‖p(t) − p_ref(t)‖ (m) of ``side``'s tool centre point, against the desired position
    (``reference="desired"``) or against where the tool started (``"initial"``)."""
    p = run.signal(f"pose_measured_{side}")[:, :3]
    if reference == "desired":
        ref = run.signal(f"pose_desired_{side}")[:, :3]
    elif reference == "initial":
        ref = p[:1]
    else:
        raise ValueError(f"reference must be desired or initial, got {reference!r}")
    return np.linalg.norm(p - ref, axis=1)


@dataclass
class CbfTask:
    """One CBF task's rows: ``h`` (N × rows, NaN where a row has no value: before the first
    tick, or a joint without a position limit), each row's ``threshold``, the ``point`` (or
    joint) it keeps away, the ``obstacle`` it keeps away from and its ``group`` (the wall's name,
    the self-collision threshold class torso / head / arm, or ``joint``)."""

    h: np.ndarray
    threshold: np.ndarray
    points: list[str]
    obstacles: list[str]
    groups: list[str]

    @property
    def distance(self) -> np.ndarray:
        """The safety distance of each row, ``h + threshold`` (m)."""
        return self.h + self.threshold


def _hierarchy_tasks(run: RunData) -> list[str]:
    name = str(run.scenario.get("hierarchy", "figure11_admittance_posture"))
    path = Path(name) if name.endswith(".yaml") else CONFIGS_DIR / "hierarchies" / f"{name}.yaml"
    levels = _read_yaml(path).get("levels") or []
    tasks = [t.get("task") for level in levels for t in level.get("tasks") or []]
    return [t for t in tasks if t in CBF_TASKS]


def _threshold(run: RunData, task: str, key: str | None) -> float:
    if task == "virtual_walls" and "virtual_wall_min_distance" in run.controller:
        return float(run.controller["virtual_wall_min_distance"])
    if task == "self_collisions":
        classes = run.controller.get("self_collision_min_distance") or {}
        if key in classes:
            return float(classes[key])
    if task == "joint_limits":
        return 0.0
    return float((run.summary.get("cbf_thresholds_m") or {}).get(f"{task}[0]", math.nan))


def _cbf_layout(run: RunData, task: str) -> list[tuple[str, str, str, float]]:
    """(point, obstacle, group, threshold) per row of ``task``, in the controller's order."""
    safety = run.robot.get("safety") or {}
    if task == "joint_limits":
        return [(n, "", "joint", 0.0) for n in COMMANDED_VELOCITIES]
    if task == "virtual_walls":
        return [
            (p, w["name"], w["name"], _threshold(run, task, None))
            for w in safety.get("walls") or []
            for p in w.get("points") or []
        ]
    kinds = {o["name"]: o.get("kind", "point") for o in safety.get("obstacles") or []}
    segments, boxes = [], {}
    for pair in safety.get("pairs") or []:
        cls = pair.get("threshold")
        rows = [(p, pair["obstacle"], cls, _threshold(run, task, cls)) for p in pair["points"]]
        if kinds.get(pair["obstacle"]) == "box":
            boxes.setdefault(pair["obstacle"], []).extend(rows)
        else:
            segments.extend(rows)
    return segments + [r for rows in boxes.values() for r in rows]


def cbf_by_task(run: RunData) -> dict[str, CbfTask]:
    """The ``cbf_values`` signal split by task (``joint_limits``, ``self_collisions``,
    ``virtual_walls``, in the controller's order) with each row's threshold and labels."""
    h = run.signal("cbf_values").astype(float)
    h = np.where(np.isfinite(h), h, np.nan)
    try:
        layout = {task: _cbf_layout(run, task) for task in _hierarchy_tasks(run)}
    except (KeyError, TypeError) as e:
        raise RunDataError(
            f"{run.path / 'robot.yaml'}: safety: malformed walls/obstacles/pairs ({e!r})"
        ) from None
    n = sum(len(rows) for rows in layout.values())
    if n != h.shape[1]:
        raise RunDataError(
            f"{run.path / 'timeseries.npz'}: cbf_values has {h.shape[1]} columns but the "
            f"hierarchy {run.scenario.get('hierarchy')!r} with this robot.yaml gives {n} "
            f"({', '.join(f'{k}: {len(v)}' for k, v in layout.items())})"
        )
    out, start = {}, 0
    for task, rows in layout.items():
        stop = start + len(rows)
        points, obstacles, groups, thresholds = (list(c) for c in zip(*rows, strict=True))
        out[task] = CbfTask(h[:, start:stop], np.array(thresholds), points, obstacles, groups)
        start = stop
    return out


# --- figures ---------------------------------------------------------------------------------


def _axes(axes: Sequence[Axes] | None, n: int, height: float = 2.2, sharex=True) -> list[Axes]:
    if axes is not None:
        axes = list(np.ravel(axes))
        if len(axes) != n:
            raise ValueError(f"expected {n} axes, got {len(axes)}")
        return axes
    fig = Figure(figsize=(9, 0.6 + height * n), layout="constrained")
    return list(np.atleast_1d(fig.subplots(n, 1, sharex=sharex, squeeze=False)[:, 0]))


def _shade(ax: Axes, intervals: list[tuple[float, float]]) -> None:
    for i, (a, b) in enumerate(intervals):
        ax.axvspan(a, b, color=GUIDED_COLOR, alpha=0.25, lw=0, label="guided" if i == 0 else None)


def _finish(axes: list[Axes], title: str) -> Figure:
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig = axes[0].figure
    if title and len(fig.axes) == len(axes):  # a figure of our own: title it
        fig.suptitle(title)
    return fig


def _nanmin(x: np.ndarray, axis: int) -> np.ndarray:
    m = np.min(np.where(np.isnan(x), np.inf, x), axis=axis)
    return np.where(np.isinf(m), np.nan, m)


GROUP_TITLES = {
    "torso": "distance from the torso",
    "head": "distance from the head",
    "arm": "distance from the other arm",
}


def plot_distances(
    run: RunData,
    points: Sequence[str] | None = None,
    axes: Sequence[Axes] | None = None,
    shade: bool = True,
) -> Figure:
    """Figs. 7a–c / 9a: safety distances (solid) against their thresholds (red dashed).

    One panel per virtual wall, then one per self-collision class (torso, head, other arm); in
    each, one line per point: its smallest distance (h + threshold) to that panel's obstacles.
    ``points`` keeps only those points (``["right_tool"]`` for Fig. 9a).
    """
    cbf = cbf_by_task(run)
    panels: dict[tuple[str, str], list[int]] = {}
    for task in ("virtual_walls", "self_collisions"):
        if task not in cbf:
            continue
        group_order = ["torso", "head", "arm"] if task == "self_collisions" else []
        groups = cbf[task].groups
        for g in group_order + [g for g in dict.fromkeys(groups) if g not in group_order]:
            rows = [
                i
                for i, (p, gi) in enumerate(zip(cbf[task].points, groups, strict=True))
                if gi == g and (points is None or p in points)
            ]
            if rows:
                panels[(task, g)] = rows
    if not panels:
        raise RunDataError(f"{run.path}: no safety distances for points {points}")
    axes = _axes(axes, len(panels))
    intervals = guided_intervals(run) if shade else []
    for ax, ((task, group), rows) in zip(axes, panels.items(), strict=True):
        c = cbf[task]
        d = c.distance[:, rows]
        pts = [c.points[i] for i in rows]
        for p in dict.fromkeys(pts):
            ax.plot(run.t, _nanmin(d[:, [k for k, q in enumerate(pts) if q == p]], axis=1), label=p)
        for thr in np.unique(c.threshold[rows]):
            ax.axhline(thr, **LIMIT_STYLE, label=f"threshold {thr:g} m")
        _shade(ax, intervals)
        ax.set_title(
            f"distance from the virtual wall {group}"
            if task == "virtual_walls"
            else GROUP_TITLES.get(group, group),
            fontsize=10,
        )
        ax.set_ylabel("[m]")
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _finish(axes, f"{run.name}: safety distances")


def plot_joints(
    run: RunData,
    side: str | None = None,
    velocities: bool = True,
    axes: Sequence[Axes] | None = None,
    shade: bool = True,
) -> Figure:
    """Figs. 7d / 12c / 16 top / 18 middle: normalized joint positions (and velocities) of the
    torso and ``side``'s arm (``"both"`` arms; ``None``: :func:`active_side`) against ±1.

    Torso solid, left arm dotted, right arm dot-dashed, as in the paper.
    """
    sides = _sides(side if side is not None else active_side(run))
    nj = normalized_joints(run)
    keep = [i for i, n in enumerate(nj.names) if not n.startswith(("left", "right"))]
    keep += [i for s in sides for i, n in enumerate(nj.names) if n.startswith(f"{s}_")]
    series = [("position", nj.position)] + ([("velocity", nj.velocity)] if velocities else [])
    axes = _axes(axes, len(series), height=2.6)
    intervals = guided_intervals(run) if shade else []
    for ax, (label, values) in zip(axes, series, strict=True):
        for i in keep:
            name = nj.names[i]
            part = name.split("_")[0] if name.startswith(("left", "right")) else "torso"
            ax.plot(run.t, values[:, i], PART_STYLE[part], lw=1.0, label=name)
        for limit in (-1.0, 1.0):
            ax.axhline(limit, **LIMIT_STYLE)
        _shade(ax, intervals)
        ax.set_ylabel(f"normalized {label}")
        peak = np.nanmax(np.abs(values[:, keep]), initial=1.0)
        ax.set_ylim(-1.05 * max(peak, 1.2), 1.05 * max(peak, 1.2))  # never hide an excess
    axes[0].legend(fontsize=7, ncol=2, loc="center left", bbox_to_anchor=(1.0, 0.5))
    arms = "both arms" if len(sides) == 2 else f"{sides[0]} arm"
    return _finish(axes, f"{run.name}: joints of the torso and {arms}")


WRENCH_SOURCES = {
    "external": "wrench_W_external_{}",  # the F/T filter's interaction wrench, W, at the TCP
    "raw": "wrench_S_{}",  # the wrist sensor's reading, sensor frame, tool weight included
    "operator": "operator_wrench_{}",  # what the simulated person applied, W
}


def plot_wrench(
    run: RunData,
    side: str | None = None,
    source: str = "external",
    velocity: bool = False,
    axes: Sequence[Axes] | None = None,
    shade: bool = True,
) -> Figure:
    """Figs. 9b / 12a / 18 top: the wrench at ``side``'s wrist, force (top) and moment (bottom),
    the guided phase shaded cyan; ``velocity`` adds the tool's linear velocity (Fig. 9b bottom).

    ``source``: ``external`` (compensated interaction wrench in W, what the admittance sees),
    ``raw`` (the F/T reading in the sensor frame) or ``operator`` (what the person applied).
    """
    side = side or active_side(run)
    if source not in WRENCH_SOURCES:
        raise ValueError(f"source must be one of {list(WRENCH_SOURCES)}, got {source!r}")
    w = run.signal(WRENCH_SOURCES[source].format(side))
    panels = [("force [N]", w[:, :3], ("$f_x$", "$f_y$", "$f_z$"))]
    panels.append(("moment [N·m]", w[:, 3:6], (r"$\tau_x$", r"$\tau_y$", r"$\tau_z$")))
    if velocity:
        p = run.signal(f"pose_measured_{side}")[:, :3]
        v = np.gradient(p, run.t, axis=0) if len(run.t) > 1 else np.zeros_like(p)
        panels.append(("tool velocity [m/s]", v, ("$v_x$", "$v_y$", "$v_z$")))
    axes = _axes(axes, len(panels))
    intervals = guided_intervals(run, side) if shade else []
    for ax, (label, values, names) in zip(axes, panels, strict=True):
        for k, name in enumerate(names):
            ax.plot(run.t, values[:, k], lw=1.0, label=name)
        _shade(ax, intervals)
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _finish(axes, f"{run.name}: {source} wrench, {side} wrist")


def plot_tool_tracking(
    run: RunData,
    side: str | None = None,
    orientation: bool = False,
    axes: Sequence[Axes] | None = None,
    shade: bool = True,
) -> Figure:
    """Figs. 12b / 16 bottom / 18 bottom: ``side``'s tool x, y, z, actual (blue solid) against
    desired (red dashed); ``orientation`` adds the quaternion (w, x, y, z)."""
    side = side or active_side(run)
    actual = run.signal(f"pose_measured_{side}")
    desired = run.signal(f"pose_desired_{side}")
    n = 3 + int(orientation)
    axes = _axes(axes, n, height=1.8)
    intervals = guided_intervals(run, side) if shade else []
    for k, ax in enumerate(axes[:3]):
        ax.plot(run.t, actual[:, k], "b-", lw=1.2, label="actual")
        ax.plot(run.t, desired[:, k], "r--", lw=1.2, label="desired")
        ax.set_ylabel(f"{'xyz'[k]} [m]")
    if orientation:
        qa, qd = actual[:, 3:7].copy(), desired[:, 3:7]
        qa[np.sum(qa * qd, axis=1) < 0] *= -1  # q and -q are one orientation: match the sign
        ax = axes[3]
        for k, name in enumerate("wxyz"):
            (line,) = ax.plot(run.t, qa[:, k], "-", lw=1.0, label=f"$q_{name}$")
            ax.plot(run.t, qd[:, k], "--", lw=1.0, color=line.get_color())
        ax.set_ylabel("quaternion")
        ax.legend(fontsize=7, ncol=4, loc="center left", bbox_to_anchor=(1.0, 0.5))
    for ax in axes:
        _shade(ax, intervals)
    axes[0].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _finish(axes, f"{run.name}: {side} tool, actual vs desired")


def plot_joint_drift(
    runs: Sequence[RunData], side: str | None = None, ax: Axes | None = None
) -> Figure:
    """Figs. 12c vs 13c in one number per time: :func:`joint_drift` of each run."""
    axes = _axes(None if ax is None else [ax], 1, height=3.0)
    for run in runs:
        axes[0].plot(run.t, joint_drift(run, side), label=run.name)
    axes[0].set_ylabel(r"$\|q_{arm}(t) - q_{arm}(0)\|$ [rad]")
    axes[0].legend(fontsize=8)
    return _finish(axes, "internal joint drift")


# --- summaries -------------------------------------------------------------------------------


def format_verdict(run: RunData) -> str:
    """The verdict of ``summary.json`` in one line: PASS or FAIL, then every check."""
    verdict = run.summary.get("verdict")
    if not isinstance(verdict, dict):
        return f"{run.name}: no verdict in summary.json"
    checks = ", ".join(f"{k}={v}" for k, v in verdict.items() if k != "pass")
    return f"{run.name}: {'PASS' if verdict.get('pass') else 'FAIL'} ({checks})"


def summary_rows(runs: Sequence[RunData]) -> list[dict]:
    """One flat dict per run of the figures ``compare_runs`` shows (``None`` where absent)."""
    rows = []
    for run in runs:
        s = run.summary
        guided = guided_intervals(run)
        row = {
            "run": run.name,
            "experiment": s.get("experiment"),
            "pass": (s.get("verdict") or {}).get("pass"),
            "simulated_s": s.get("simulated_time_s"),
            "real_time_factor": s.get("real_time_factor"),
            "tick_median_us": s.get("tick_time_median_us"),
            "tick_p99_us": s.get("tick_time_p99_us"),
            "largest_limit_excess": s.get("largest_limit_excess"),
            "guided_s": sum(b - a for a, b in guided) if guided else 0.0,
            "bunches_in_box": (s.get("verdict") or {}).get("bunches_in_box"),
        }
        for task, margin in (s.get("min_cbf_margin_m") or {}).items():
            row[f"min_margin_{task}"] = margin
        rows.append(row)
    return rows


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def summary_table(runs: Sequence[RunData]) -> str:
    """:func:`summary_rows` as a fixed-width text table, one column per run."""
    rows = summary_rows(runs)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    cells = [[k] + [_fmt(r.get(k)) for r in rows] for k in keys]
    widths = [max(len(row[i]) for row in cells) for i in range(len(rows) + 1)]
    return "\n".join(
        "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells
    )


def compare_runs(runs: Sequence[RunData], axes: Sequence[Axes] | None = None) -> Figure:
    """The runs' summaries side by side: a table of :func:`summary_rows` (top) and each CBF
    task's smallest margin per run (bottom; below zero means a threshold was crossed)."""
    rows = summary_rows(runs)
    if not rows:
        raise ValueError("compare_runs needs at least one run")
    if axes is None:
        fig = Figure(figsize=(9, 7), layout="constrained")
        axes = fig.subplots(2, 1, height_ratios=[3, 2])
    table_ax, bar_ax = _axes(axes, 2)
    keys = [k for k in dict.fromkeys(k for r in rows for k in r) if k != "run"]
    table_ax.axis("off")
    table = table_ax.table(
        cellText=[[_fmt(r.get(k)) for r in rows] for k in keys],
        rowLabels=keys,
        colLabels=[r["run"] for r in rows],
        loc="center",
    )
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    tasks = list(dict.fromkeys(k for r in rows for k in r if k.startswith("min_margin_")))
    width = 0.8 / max(len(rows), 1)
    x = np.arange(len(tasks))
    for i, r in enumerate(rows):
        values = [np.nan if r.get(k) is None else r[k] for k in tasks]
        bar_ax.bar(x + (i - (len(rows) - 1) / 2) * width, values, width, label=r["run"])
    bar_ax.axhline(0.0, **LIMIT_STYLE)
    bar_ax.set_xticks(x, [k.removeprefix("min_margin_") for k in tasks])
    bar_ax.set_ylabel("smallest CBF margin h")
    bar_ax.legend(fontsize=8)
    bar_ax.grid(True, axis="y", alpha=0.3)
    fig = table_ax.figure
    fig.suptitle("run summaries")
    return fig


# --- campaigns -------------------------------------------------------------------------------

#: The files that make a folder a campaign folder (``canopies-drake campaign SPEC --out DIR``;
#: :mod:`canopies_drake.campaign.results` describes them).
CAMPAIGN_FILES = ("campaign.yaml", "results.parquet", "rows.jsonl")


def is_campaign_folder(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a folder holding any of :data:`CAMPAIGN_FILES`."""
    folder = Path(path)
    return folder.is_dir() and any((folder / f).is_file() for f in CAMPAIGN_FILES)


def recorded_runs(path: str | os.PathLike[str]) -> int | None:
    """The complete lines of the campaign folder's ``rows.jsonl`` (the runs recorded so far,
    which the table catches up with when a session ends), or None without one. Read only: a
    line cut short by a killed driver is not counted (the next session drops it)."""
    record = Path(path) / "rows.jsonl"
    try:
        data = record.read_bytes()
    except OSError:
        return None
    return sum(1 for line in data[: data.rfind(b"\n") + 1].splitlines() if line.strip())


def load_campaign(path: str | os.PathLike[str]) -> pa.Table:
    """The results table of the campaign folder ``path`` (``results.parquet``: one row per run,
    columns as :mod:`canopies_drake.campaign.results` documents them) as a ``pyarrow.Table``;
    ``table.to_pandas()`` gives a pandas DataFrame where pandas is installed (it is not a
    dependency), ``table.column("passed").to_pylist()`` a column, ``table.to_pylist()`` the rows.

    Not :func:`canopies_drake.campaign.load_campaign`, which loads a campaign *spec*. A folder
    without a readable table raises :class:`RunDataError` naming it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(path)
    if not folder.is_dir():
        what = "is not a directory" if folder.exists() else "does not exist"
        raise RunDataError(f"campaign folder {folder} {what}")
    results = folder / "results.parquet"
    if not results.is_file():
        if (folder / "campaign.yaml").is_file():
            recorded = recorded_runs(folder) or 0
            raise RunDataError(
                f"campaign folder {folder} has no results.parquet yet: the table is written when "
                f"a session ends (rows.jsonl records {recorded} runs; run the campaign again to "
                "resume it and write the table)"
            )
        raise RunDataError(
            f"{folder} is not a campaign folder: no results.parquet "
            f"(`canopies-drake campaign SPEC --out {folder}` writes one)"
        )
    try:
        table = pq.read_table(results)
    except (OSError, pa.ArrowException) as e:
        raise RunDataError(f"{results}: not a readable parquet file: {e}") from None
    missing = [c for c in ("run", "passed") if c not in table.column_names]
    if missing:
        raise RunDataError(f"{results}: not a campaign results table (no {', '.join(missing)})")
    return table


def campaign_spec(path: str | os.PathLike[str]) -> dict | None:
    """The campaign folder's resolved spec (``campaign.yaml``) as plain YAML data, or None if
    the folder has none; :class:`RunDataError` if it is unreadable."""
    spec = Path(path) / "campaign.yaml"
    return _read_yaml(spec) if spec.is_file() else None


def _spec_identity(data: dict) -> dict:
    axes = [{k: v for k, v in a.items() if v is not None} for a in data.get("axes") or []]
    return {
        "scenario": data.get("scenario"),
        "seed": data.get("seed", 0),
        "overrides": list(data.get("overrides") or []),
        "axes": axes,
    }


def matching_spec(spec: dict) -> str | None:
    """The name of the spec under ``configs/campaigns/`` whose scenario, seed, overrides and
    axes ``spec`` has (a campaign folder does not record the name it was started with), or
    None if no file there matches (another file, or one changed since)."""
    identity = _spec_identity(spec)
    for path in sorted((CONFIGS_DIR / "campaigns").glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            continue
        if isinstance(data, dict) and _spec_identity(data) == identity:
            return path.stem
    return None


def format_campaign(path: str | os.PathLike[str], max_failures: int = 10) -> str:
    """The campaign folder's report (:func:`canopies_drake.campaign.report.format_report`), as
    ``canopies-drake report DIR`` prints it."""
    from canopies_drake.campaign.report import format_report

    table = load_campaign(path)
    spec = campaign_spec(path)
    name = None
    if spec is not None:
        match = matching_spec(spec)
        name = (
            f"{match} (matches configs/campaigns/{match}.yaml)"
            if match
            else "(matches no file of configs/campaigns/)"
        )
    return format_report(
        table,
        spec,
        folder=str(path),
        spec_name=name,
        recorded=recorded_runs(path),
        max_failures=max_failures,
    )


def campaign_from_env(
    spec: str = "smoke",
    var: str = "CANOPIES_CAMPAIGN",
    out_dir: str | os.PathLike[str] | None = None,
    workers: int | None = None,
) -> Path:
    """The campaign folder named by the environment variable ``var``; if it is unset, runs the
    campaign spec ``spec`` (on ``workers`` local processes, default the CPUs) into a new folder
    under ``out_dir`` (default: a new temporary folder) and returns that."""
    path = os.environ.get(var)
    if path:
        return Path(path)
    import tempfile

    from canopies_drake.campaign import load_campaign as load_spec
    from canopies_drake.campaign import run_campaign

    parent = Path(tempfile.mkdtemp(prefix="canopies-campaign-") if out_dir is None else out_dir)
    folder = parent / Path(spec).stem
    run_campaign(load_spec(spec), folder, workers=workers)
    return folder


def _grid(n: int, axes: Sequence[Axes] | None, height: float) -> list[Axes]:
    """``n`` panels: the ``axes`` given, or a new figure's, in two columns beyond three."""
    if axes is not None:
        axes = list(np.ravel(axes))
        if len(axes) != n:
            raise ValueError(f"expected {n} axes, got {len(axes)}")
        return axes
    cols = 1 if n <= 3 else 2
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(9 if cols == 1 else 12, 0.8 + height * rows), layout="constrained")
    grid = np.ravel(fig.subplots(rows, cols, squeeze=False))
    for ax in grid[n:]:
        ax.set_visible(False)
    return list(grid[:n])


def _empty(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="gray")


def plot_campaign_rates(
    table: pa.Table, spec: dict | None = None, bins: int = 4, axes: Sequence[Axes] | None = None
) -> Figure:
    """One panel per campaign axis: the pass rate per bin (with its 95 % Wilson interval),
    help requests per bunch and, for unoccluded bunches, per unoccluded bunch
    (:func:`canopies_drake.campaign.report.rates_by_axis`). Numeric axes plot each quantile
    bin at the median of its values (log scale for ``log_uniform``); choices one per value."""
    from canopies_drake.campaign.report import CHOICE_KINDS, axes_of, rates_by_axis

    by_axis = rates_by_axis(table, spec, bins)
    kinds = {a.path: a.kind for a in axes_of(table, spec)}
    panels = _grid(max(len(by_axis), 1), axes, 2.4)
    if not by_axis:
        _empty(panels[0], "the campaign varies no axis")
    for ax, (path, rows) in zip(panels, by_axis.items(), strict=False):
        categorical = kinds.get(path) in CHOICE_KINDS or any(isinstance(r.value, str) for r in rows)
        x = np.arange(len(rows)) if categorical else np.array([r.value for r in rows], float)
        rate = np.array([r.pass_rate for r in rows])
        low = rate - np.array([r.pass_low for r in rows])
        high = np.array([r.pass_high for r in rows]) - rate
        ax.errorbar(x, rate, yerr=[low, high], fmt="o-", capsize=3, label="passed (95 % CI)")
        ax.plot(x, [r.help_per_bunch for r in rows], "s--", label="help requests / bunch")
        ax.plot(
            x,
            [r.unoccluded_help_per_bunch for r in rows],
            "^:",
            label="help requests / unoccluded bunch",
        )
        if categorical:
            ax.set_xticks(x, [r.label for r in rows])
        elif kinds.get(path) == "log_uniform":
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())  # the decades only: no overlaps
        ax.set_xlabel(path)
        ax.set_ylabel("rate")
        ax.set_ylim(-0.05, max(1.05, *(r.help_per_bunch for r in rows if r.bunches)))
        ax.grid(True, alpha=0.3)
    panels[0].legend(fontsize=8)
    fig = panels[0].figure
    if axes is None:
        fig.suptitle(f"pass and help-request rates per axis ({table.num_rows} runs)")
    return fig


def _histogram(ax: Axes, x: np.ndarray, **style) -> None:
    ax.hist(x, bins=int(np.clip(np.sqrt(x.size) * 2, 10, 60)), **style)


def plot_campaign_margins(table: pa.Table, axes: Sequence[Axes] | None = None) -> Figure:
    """One panel per CBF task: the histogram of the runs' smallest margins [mm; joint limits:
    mm or mrad], with the verdict's -1 mm tolerance (red); a margin left of it is a violation."""
    from canopies_drake.campaign.report import MARGIN_TOLERANCE, floats, margin_distributions

    distributions = margin_distributions(table)
    panels = _grid(len(distributions), axes, 2.2)
    for ax, (task, d) in zip(panels, distributions.items(), strict=True):
        x = floats(table, f"min_cbf_margin_{task}")
        x = 1e3 * x[np.isfinite(x)]
        ax.axvline(1e3 * MARGIN_TOLERANCE, **LIMIT_STYLE, label="-1 mm tolerance")
        if x.size:
            _histogram(ax, x, color="tab:blue")
            ax.set_title(
                f"{task}: {d.n} runs, min {x.min():.2f}, median {np.median(x):.1f}, "
                f"{d.below} below -1 mm",
                fontsize=9,
            )
        else:
            _empty(ax, f"{task}: no run has this task")
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
    panels[-1].set_xlabel("smallest CBF margin h over the run [mm]")
    panels[0].legend(fontsize=8)
    fig = panels[0].figure
    if axes is None:
        fig.suptitle("smallest CBF margin per run")
    return fig


def plot_seconds_per_bunch(table: pa.Table, ax: Axes | None = None) -> Figure:
    """The histogram of the runs' simulated seconds per bunch in the box, with its median."""
    from canopies_drake.campaign.report import floats

    (ax,) = _grid(1, None if ax is None else [ax], 3.0)
    x = floats(table, "seconds_per_bunch")
    x = x[np.isfinite(x)]
    if x.size:
        _histogram(ax, x, color="tab:green")
        median = float(np.median(x))
        ax.axvline(median, color="black", linestyle=":", label=f"median {median:.1f} s")
        ax.legend(fontsize=8)
    else:
        _empty(ax, "no run put a bunch in the box")
    ax.set_xlabel("simulated time per bunch in the box [s]")
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"seconds per bunch ({x.size} of {table.num_rows} runs harvested)")
    return ax.figure
