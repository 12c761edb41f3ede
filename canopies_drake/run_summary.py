"""A run's summary: its verdict and figures from the logged arrays, events and the final state
(:func:`canopies_drake.runner.simulate` writes them to ``summary.json``).

Harvest: the bunches in the box (the centre of mass inside it; on hardware unknown), safety
(every CBF value within :data:`CBF_TOLERANCE` of its threshold, every joint within
:data:`LIMIT_TOLERANCE` of its limits), the FSM's help sequence; lab: each scripted push's
figures; every run: the controller's faults and stops and how the robot moved (the largest
measured joint speed over its limit, command chatter).
"""

from __future__ import annotations

import math

import numpy as np

from canopies_drake.bunch_geometry import bunch_mass_properties
from canopies_drake.diagram import LOG_PERIOD
from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS
from canopies_drake.robot_model import home_positions
from canopies_drake.station.sim_station import Station

#: How far below its threshold a CBF value may dip and still pass [m]: the issue's 1 mm, the
#: sampled-data CBF's second-order error over one tick (summary.json prints it).
CBF_TOLERANCE = 1e-3
#: How far past a position limit a joint may go and still pass [rad or m].
LIMIT_TOLERANCE = 1e-3


def fault_figures(controller_events: list[dict], t_end: float) -> dict:
    """The controller's faults and protective stops: onsets per fault kind, the number of
    stops and the total time stopped [s] up to ``t_end``, and whether a stop still holds."""
    from canopies_drake.hqp.faults import FAULT_KINDS

    counts = dict.fromkeys(FAULT_KINDS, 0)
    stops, stopped_s, since = 0, 0.0, None
    for e in controller_events:
        if e["kind"] == "fault":
            counts[e["fault"]] += 1
        elif e["kind"] == "protective_stop":
            stops, since = stops + 1, e["time"]
        elif e["kind"] == "resume" and since is not None:
            stopped_s, since = stopped_s + e["time"] - since, None
    if since is not None:
        stopped_s += t_end - since
    return {
        "fault_counts": counts,
        "protective_stops": stops,
        "protective_stop_s": stopped_s,
        "stopped_at_end": since is not None,
    }


def run_figures(scenario, robot, station, context, arrays, events, h) -> dict:
    """The verdict and figures of a ``hold``, ``harvest`` or ``lab`` run (module docstring);
    ``station`` None for a run on hardware, ``h`` the builder's result (None for a hold)."""
    if scenario.experiment == "harvest":
        return _harvest_summary(scenario, robot, station, context, arrays, events, h)
    if scenario.experiment == "lab":
        return _lab_summary(scenario, robot, context, arrays, h)
    home = home_positions(robot, scenario.initial_base_pose)
    deviation = float(np.max(np.abs(arrays["joint_position_measured"] - home[None, :])))
    return {"max_home_deviation": deviation, "verdict": {"pass": deviation < 0.01}}


def bunch_in_box(station: Station, context, index: int) -> bool:
    """Whether bunch ``index`` lies in the collecting box: its centre of mass inside the box's
    0.40 x 0.50 m floor and below its 0.35 m rim height (box frame). The centre of mass, not
    the peduncle frame: a bunch that tips over in the box lies with its stem (which has no
    collision geometry) through the floor, its peduncle frame 6 cm under it."""
    plant = station.plant
    pc = plant.GetMyContextFromRoot(context)
    handle = station.bunches[index]
    bunch = plant.GetBodyByName("peduncle", handle.model_instance)
    com_P, _ = bunch_mass_properties(handle.config)
    box = plant.GetFrameByName("collecting_box").CalcPoseInWorld(pc)
    p = box.inverse() @ (bunch.EvalPoseInWorld(pc) @ com_P)
    return bool(abs(p[0]) < 0.2 and abs(p[1]) < 0.25 and 0.0 < p[2] < 0.35)


#: A command "reverses" when its rate changes sign between two extrema this far apart, as a
#: fraction of its velocity limit.
CHATTER_SWING = 0.2


def motion_figures(robot, arrays) -> dict:
    """How the robot moved: the largest measured joint speed over its velocity limit (torso
    and arms, Table 1's hardware limits) and whose it is, and command chatter: per commanded
    velocity, the reversals (extrema of the command at least ``CHATTER_SWING`` of its limit
    from the previous one) per second; the largest of them and whose it is."""
    from canopies_drake.hqp.hierarchy import command_limits

    _, _, v_lo, v_hi = command_limits(robot)
    limit = np.maximum(-v_lo, v_hi)
    measured = np.abs(arrays["joint_velocity_measured"][:, 3:]) / limit[2:]
    command = arrays["joint_velocity_command"] / limit
    seconds = max(float(arrays["t"][-1] - arrays["t"][0]), 1e-9) if len(arrays["t"]) else 1e-9
    reversals = [_reversals(command[:, j]) / seconds for j in range(command.shape[1])]
    worst = int(np.argmax(reversals))
    fastest = int(np.argmax(measured.max(axis=0))) if measured.size else None
    return {
        "largest_velocity_ratio": float(measured.max()) if measured.size else 0.0,
        "largest_velocity_joint": None if fastest is None else MEASURED_JOINTS[3 + fastest],
        "chatter_reversals_per_s": float(reversals[worst]),
        "chatter_command": COMMANDED_VELOCITIES[worst],
    }


def _reversals(x: np.ndarray) -> int:
    """How often the normalized command ``x`` turns back by at least ``CHATTER_SWING``."""
    count, anchor, direction = 0, x[0] if len(x) else 0.0, 0.0
    for value in x[1:]:
        step = value - anchor
        if direction == 0.0:
            if abs(step) >= CHATTER_SWING:
                direction, anchor = math.copysign(1.0, step), value
        elif step * direction > 0:
            anchor = value  # still going the same way: a new extremum
        elif abs(step) >= CHATTER_SWING:
            count, direction, anchor = count + 1, -direction, value
    return count


def _safety_figures(robot, context, arrays, h) -> dict:
    """Minimum CBF value per safety task (m or rad above its threshold), the largest joint
    limit excess (rad or m) and the solver's record."""
    ctrl = h.systems["hqp_controller"]
    names = ctrl.cbf_names
    thresholds = ctrl.GetOutputPort("cbf_thresholds").Eval(ctrl.GetMyContextFromRoot(context))
    cbf = arrays["cbf_values"]  # inf before the first tick and for rows without a limit
    margins = {}
    for task in dict.fromkeys(n.split("[")[0] for n in names):
        values = cbf[:, [i for i, n in enumerate(names) if n.startswith(task + "[")]]
        values = values[np.isfinite(values)]
        margins[task] = float(values.min()) if values.size else None
    q = arrays["joint_position_measured"][:, 3:]
    lo = np.array([j.position[0] for j in robot.joints])
    hi = np.array([j.position[1] for j in robot.joints])
    excess = float(np.max(np.maximum(q - hi, lo - q).clip(min=0.0)))
    status = arrays["solver_status"]
    return {
        "min_cbf_margin_m": margins,
        "cbf_thresholds_m": {
            n: float(t) for n, t in zip(names, thresholds, strict=True) if n.endswith("[0]")
        },
        "largest_limit_excess": excess,
        "tolerances": {"cbf_m": CBF_TOLERANCE, "joint_limit": LIMIT_TOLERANCE},
        "safety_respected": bool(
            all(m is None or m > -CBF_TOLERANCE for m in margins.values())
            and excess < LIMIT_TOLERANCE
        ),
        "solver_status_counts": {
            str(int(k)): int(n)
            for k, n in zip(*np.unique(status[:, 0], return_counts=True), strict=True)
        },
        "tick_time_median_us": float(np.median(status[:, 2]) * 1e6),
        "tick_time_p99_us": float(np.percentile(status[:, 2], 99) * 1e6),
        **motion_figures(robot, arrays),
    }


def help_sequence_ok(kinds: list[str]) -> bool:
    """Whether every help request in the event ``kinds`` is followed by the end of its guided
    phase (``guided_end``, or ``guided_timeout`` when the bunch is given up) before any cut or
    release; a request asked again (another ``help_request``) waits for the same end, and
    bunches harvested autonomously before it do not count."""
    ends = ("guided_end", "guided_timeout", "cut", "release")
    order = [k for k in kinds if k == "help_request" or k in ends]
    requests = [i for i, k in enumerate(order) if k == "help_request"]

    def guided_to_its_end(i: int) -> bool:
        end = next((k for k in order[i + 1 :] if k in ends), None)
        return end in ("guided_end", "guided_timeout")

    return bool(requests) and all(guided_to_its_end(i) for i in requests)


def harvest_verdict(in_box: list[bool] | None, events: list[dict], safety: bool) -> dict:
    """A harvest's verdict from which bunches lie in the box (None on hardware, where the
    controller does not see into it: then ``bunches_released`` counts the FSM's releases
    instead), the FSM's events and whether safety held. It passes when safety held, the FSM
    finished, every bunch is in the box (where that is known) and, after a help request, the
    help sequence was followed."""
    kinds = [e["kind"] for e in events]
    if in_box is None:
        verdict = {"bunches_in_box": None, "all_bunches_in_box": None}
        verdict["bunches_released"] = kinds.count("release")
    else:
        verdict = {
            "bunches_in_box": int(sum(in_box)),
            "all_bunches_in_box": bool(all(in_box)) if in_box else False,
        }
    verdict["safety_respected"] = safety
    verdict["finished"] = bool(events and events[-1]["phase"] == "done")
    if "help_request" in kinds:
        verdict["help_then_guided_then_autonomous"] = help_sequence_ok(kinds)
    counted = ("bunches_in_box", "bunches_released")
    verdict["pass"] = all(v for k, v in verdict.items() if k not in counted and v is not None)
    return verdict


def _harvest_summary(scenario, robot, station, context, arrays, events, h) -> dict:
    figures = _safety_figures(robot, context, arrays, h)
    if station is None:  # on hardware: the controller does not see into the box
        names = [b.name for b in scenario.vineyard.layout()]
        in_box = None
    else:
        names = [b.config.name for b in station.bunches]
        in_box = [bunch_in_box(station, context, i) for i in range(len(station.bunches))]
    verdict = harvest_verdict(in_box, events, figures.pop("safety_respected"))
    times = {}
    for e in events:
        times.setdefault(f"{e['kind']}:{e['phase']}", e["time"])
    guided = [e for e in events if e["kind"] == "guided_end"]
    return {
        "verdict": verdict,
        "bunches": dict(zip(names, in_box or [None] * len(names), strict=True)),
        **figures,
        "event_times_s": times,
        "no_contact_before_return_s": guided[0].get("no_contact_s") if guided else None,
    }


def _at(arrays, t: float) -> int:
    """Index of the first sample at or after ``t`` (the last one past the end)."""
    return min(int(np.searchsorted(arrays["t"], t)), len(arrays["t"]) - 1)


#: A constraint push "stops" the tool when, over its last :data:`STOP_WINDOW` s, the operator
#: still pulls with at least STOP_MIN_PULL [N], the tool's mean speed stays below
#: STOP_MAX_SPEED [m/s] and some CBF row is within STOP_MAX_MARGIN [m] of its threshold.
STOP_WINDOW, STOP_MIN_PULL, STOP_MAX_SPEED, STOP_MAX_MARGIN = 1.0, 10.0, 0.005, 0.005


def _push_window(arrays, push, free_space: bool) -> dict:
    """Figures of one scripted push: how far the tool moved along the initial push direction
    [m], and over the push's last :data:`STOP_WINDOW` s its mean speed (path length over time)
    and mean speed along the operator's pull [m/s], the mean pull [N] and the smallest CBF
    value above its threshold [m]."""
    side = push.side
    p = arrays[f"pose_measured_{side}"][:, :3]
    i0, i1 = _at(arrays, push.t_start), _at(arrays, push.t_end) - 1
    direction = (np.asarray(push.toward_W) - p[i0]) if push.toward_W else push.force_W
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    tail = slice(_at(arrays, push.t_end - STOP_WINDOW), i1 + 1)
    steps = np.diff(p[tail], axis=0)
    span = max(LOG_PERIOD * len(steps), LOG_PERIOD)
    force = arrays[f"operator_wrench_{side}"][tail, :3]
    pull = np.linalg.norm(force, axis=1)
    f_hat = force[1:] / np.maximum(pull[1:, None], 1e-9)
    cbf = arrays["cbf_values"][tail]
    finite = np.isfinite(cbf)
    return {
        "moved_along_push_m": float((p[i1] - p[i0]) @ d),
        "final_speed_m_s": float(np.linalg.norm(steps, axis=1).sum() / span),
        "final_speed_along_pull_m_s": float(np.einsum("ij,ij->i", steps, f_hat).sum() / span),
        "final_pull_n": float(pull.mean()),
        "closest_cbf_m": float(cbf[finite].min()) if finite.any() else None,
        "free_space": free_space,
    }


def rest_times(pushes, duration: float) -> list[float]:
    """When the tool is at rest between pushes: just before the first push, then 70 % of the way
    from each moment every push has ended (pushes may overlap, e.g. a second push before the
    first ends, which makes the tool's path a loop) to the next push, or the run's end."""
    if not pushes:
        return []
    windows = sorted((p.t_start, p.t_end) for p in pushes)
    rests, end = [windows[0][0] - 0.1], windows[0][1]
    for start, stop in windows[1:] + [(duration, duration)]:
        if start > end:  # every push has ended: a release
            rests.append(end + 0.7 * (min(start, duration) - end))
        end = max(end, stop)
    return rests


def _lab_summary(scenario, robot, context, arrays, h) -> dict:
    """Section 6.1's claims as figures and a verdict (see each kind's docstring in
    :class:`canopies_drake.experiment_config.LabConfig`)."""
    figures = _safety_figures(robot, context, arrays, h)
    verdict = {"safety_respected": figures.pop("safety_respected")}
    kind = scenario.lab.kind
    # Pushes the run did not reach (a shortened duration) say nothing.
    pushes = [p for p in scenario.lab.pushes if p.t_end <= scenario.duration]
    if kind == "hand_guiding":
        windows = [_push_window(arrays, push, free_space=k == 0) for k, push in enumerate(pushes)]
        figures["pushes"] = windows
        verdict["moves_with_the_push_in_free_space"] = bool(
            windows and windows[0]["moved_along_push_m"] > 0.1
        )
        verdict["stops_at_each_constraint"] = bool(
            len(windows) > 1
            and all(
                w["final_pull_n"] >= STOP_MIN_PULL
                and w["final_speed_m_s"] < STOP_MAX_SPEED
                and w["closest_cbf_m"] is not None
                and w["closest_cbf_m"] < STOP_MAX_MARGIN
                for w in windows[1:]
            )
        )
    elif kind == "posture":
        side = pushes[0].side if pushes else "right"
        rests = rest_times(pushes, scenario.duration)
        q = arrays["joint_position_measured"][:, 3:]
        p = arrays[f"pose_measured_{side}"][:, :3]
        first = _at(arrays, rests[0]) if rests else 0
        drift = [float(np.max(np.abs(q[_at(arrays, t)] - q[first]))) for t in rests[1:]]
        back = [float(np.linalg.norm(p[_at(arrays, t)] - p[first])) for t in rests[1:]]
        figures.update(
            {"rest_times_s": rests, "internal_drift_rad": drift, "tool_return_error_m": back}
        )
        verdict["tool_returns_after_each_release"] = bool(back and max(back) < 0.005)
        if "posture" in scenario.hierarchy:
            verdict["same_internal_configuration"] = bool(drift and max(drift) < 0.02)
    verdict["pass"] = all(verdict.values())
    return {"verdict": verdict, **figures}
