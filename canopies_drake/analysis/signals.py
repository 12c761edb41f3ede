"""What happened in a run: guided intervals, normalized joints, drift, tool error and the CBF
values by task, as Section 6's figures slice them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from canopies_drake.analysis.runs import RunData, RunDataError, read_yaml
from canopies_drake.config import CONFIGS_DIR
from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS, SIDES

if TYPE_CHECKING:
    pass

CBF_TASKS = ("joint_limits", "self_collisions", "virtual_walls")

# --- what happened ---------------------------------------------------------------------------


def sides_of(side: str | None) -> tuple[str, ...]:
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
    sides = sides_of(side)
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
    cols = [order.index(f"{s}_arm_{i}") for s in sides_of(side) for i in range(1, 8)]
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
    levels = read_yaml(path).get("levels") or []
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
