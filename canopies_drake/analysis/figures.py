"""The figures of Section 6 from a run folder, on new figures or the ``axes`` given."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from canopies_drake.analysis.runs import RunData, RunDataError
from canopies_drake.analysis.signals import (
    active_side,
    cbf_by_task,
    guided_intervals,
    joint_drift,
    normalized_joints,
    sides_of,
)

if TYPE_CHECKING:
    pass

GUIDED_COLOR = "cyan"
LIMIT_STYLE = {"color": "red", "linestyle": "--", "linewidth": 1.0}
#: Line styles of the paper: torso solid, left arm dotted, right arm dot-dashed.
PART_STYLE = {"torso": "-", "left": ":", "right": "-."}

# --- figures ---------------------------------------------------------------------------------


def new_axes(axes: Sequence[Axes] | None, n: int, height: float = 2.2, sharex=True) -> list[Axes]:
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
    axes = new_axes(axes, len(panels))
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
    sides = sides_of(side if side is not None else active_side(run))
    nj = normalized_joints(run)
    keep = [i for i, n in enumerate(nj.names) if not n.startswith(("left", "right"))]
    keep += [i for s in sides for i, n in enumerate(nj.names) if n.startswith(f"{s}_")]
    series = [("position", nj.position)] + ([("velocity", nj.velocity)] if velocities else [])
    axes = new_axes(axes, len(series), height=2.6)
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
    axes = new_axes(axes, len(panels))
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
    axes = new_axes(axes, n, height=1.8)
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
    axes = new_axes(None if ax is None else [ax], 1, height=3.0)
    for run in runs:
        axes[0].plot(run.t, joint_drift(run, side), label=run.name)
    axes[0].set_ylabel(r"$\|q_{arm}(t) - q_{arm}(0)\|$ [rad]")
    axes[0].legend(fontsize=8)
    return _finish(axes, "internal joint drift")
