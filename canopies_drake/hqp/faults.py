"""Fault detection and the protective stop of the low-level layer (numpy; no diagram).

:class:`FaultMonitor` looks at every control tick's inputs, at the measured motion against the
previous command, and at the solver's outcome. Each fault has a test and a clearing condition:

* ``non_finite_input``: a NaN or inf on any input (the measured joints, the head, a reference,
  a wrench, the posture, the mode); the detail names the inputs. Clears when all are finite.
* ``bad_mode``: a mode entry that is neither 0 (autonomous) nor 1 (guided).
* ``stale_state``: the station says its state is stale (the hardware interface's watchdog:
  no new joint or F/T message within its timeout).
* ``solver_failure``: the cascade failed (its command is zero). Clears at the next solve.
* ``frozen_measurements``: every measured joint bit-for-bit unchanged for ``frozen_ticks``
  ticks while the command moved some joint faster than ``frozen_min_rate``: a sensor link that
  repeats its last sample with fresh timestamps. Clears when a measurement changes.
* ``overpowered`` / ``blocked``: per commanded joint, the leaky integral (time constant
  ``divergence_time_constant``) of commanded minus measured rate exceeds ``divergence_rad``
  (revolute) or ``divergence_m`` (base v, torso lift) plus the servo's own lag at the commanded
  speed, ``tracking_lag |q̇|`` (a servo that trails its command by a fixed delay trails it in
  position by that much: 0.04 rad for the wrist at 1.5 rad/s). ``overpowered`` when the joint
  moved farther than commanded or against the command (a person or an obstacle drives it past
  what the servo resists), ``blocked`` when it moved less. A joint driven 0.3 rad/s past a
  still command fills the 0.05 rad threshold in ~0.35 s, 1 rad/s past in ~0.05 s; a sustained
  excess below threshold / time constant (0.25 rad/s) is not a divergence. Clears below half
  the threshold.
* ``overspeed``: a hand-guided tool measured faster than ``overspeed_factor`` times its speed
  cap (:class:`~canopies_drake.hqp.limits.ToolSpeedLimit` bounds the command; a person who
  pushes harder than the servos resist drives the tool faster): the monitored speed of
  ISO 10218-1's hand guiding. The speed is low-passed (``overspeed_time_constant``) so that a
  servo's overshoot of a tick or two does not count. Clears when it is back under the cap.

Reaction: a protective stop. While any fault is active, for ``resume_delay`` after the last
one clears, and until every hand-guided tool's wrench is below ``release_force`` (guided mode
stays disengaged until the person lets go), the command is zero. The stop then ends by itself,
and the rate limit of :class:`~canopies_drake.hqp.limits.JointLimits` restarts the motion from
rest. Each onset and clearing is an event (``fault``, ``fault_cleared``), and so are the
stop's start and end (``protective_stop``, ``resume``).

The monitor is a pure function of its :class:`MonitorState`, which it never mutates (a Drake
system keeps it in its abstract state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from canopies_drake.controller_config import FaultMonitorConfig
from canopies_drake.joint_order import COMMANDED_VELOCITIES, NUM_COMMANDED

#: Every fault kind, in the order they are reported.
FAULT_KINDS = (
    "non_finite_input",
    "bad_mode",
    "stale_state",
    "solver_failure",
    "frozen_measurements",
    "overpowered",
    "blocked",
    "overspeed",
)
#: Commanded velocities measured in m (base v, torso lift); the others in rad.
_PRISMATIC = np.zeros(NUM_COMMANDED, dtype=bool)
_PRISMATIC[[0, 3]] = True


@dataclass(frozen=True)
class MonitorState:
    """What the monitor remembers between ticks (never mutated; each tick makes a new one).

    ``active`` maps each active fault to its detail; ``stopped`` whether the protective stop
    holds; ``clear_since`` the tick time from which no fault was active (NaN while one is);
    ``q_previous`` the last finite measurement (19); ``frozen_ticks`` how many ticks in a row
    it repeated while commanding motion; ``commanded`` / ``measured`` the leaky integrals of
    commanded and measured rates (18, rad or m); ``tools`` the last position (W, m) and
    low-passed speed (m/s) of each hand-guided tool, by side.
    """

    active: tuple[tuple[str, str], ...] = ()
    stopped: bool = False
    clear_since: float = -math.inf
    q_previous: np.ndarray | None = None
    frozen_ticks: int = 0
    commanded: np.ndarray = field(default_factory=lambda: np.zeros(NUM_COMMANDED))
    measured: np.ndarray = field(default_factory=lambda: np.zeros(NUM_COMMANDED))
    tools: tuple[tuple[str, np.ndarray, float], ...] = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


@dataclass(frozen=True)
class FaultEvent:
    """One event of the monitor: ``kind`` is ``fault``, ``fault_cleared``, ``protective_stop``
    or ``resume``; ``fault`` the fault kind (empty for the stop's events); ``detail`` why."""

    time: float
    kind: str
    fault: str = ""
    detail: str = ""

    def as_dict(self) -> dict:
        return {
            "time": self.time,
            "kind": self.kind,
            "source": "controller",
            "fault": self.fault,
            "detail": self.detail,
        }


@numba.njit(cache=True)
def measured_rates(q_previous: np.ndarray, q: np.ndarray, period: float) -> np.ndarray:
    """The mean commanded-coordinate rates (18) between two measurements (19): the base's
    displacement along its heading and its yaw rate, then every other joint's rate."""
    yaw = 0.5 * (q_previous[2] + q[2])
    rates = np.empty(len(q) - 1)
    rates[0] = math.cos(yaw) * (q[0] - q_previous[0]) + math.sin(yaw) * (q[1] - q_previous[1])
    for i in range(1, len(rates)):
        rates[i] = q[i + 1] - q_previous[i + 1]
    return rates / period


@numba.njit(cache=True)
def _divergence(leak, commanded, measured, q_previous, q, previous_qdot, period, threshold, lag):
    """The leaky integrals of the command held over the last tick and of the measured rates,
    each command's divergence over its threshold and the index of the largest (the first of
    equals), the fastest command's speed, and whether ``q`` equals ``q_previous``
    (:meth:`FaultMonitor.motion_faults`)."""
    commanded = leak * commanded + period * previous_qdot
    measured = leak * measured + period * measured_rates(q_previous, q, period)
    excess = np.abs(commanded - measured) / (threshold + lag * np.abs(previous_qdot))
    unchanged = True
    for i in range(len(q)):
        if q[i] != q_previous[i]:
            unchanged = False
            break
    return commanded, measured, excess, np.argmax(excess), np.max(np.abs(previous_qdot)), unchanged


class FaultMonitor:
    """The checks and the protective stop of the module docstring, at control period
    ``period`` [s], with hand-guided tools capped at ``speed_cap`` [m/s] and servos that trail
    their command by ``tracking_lag`` [s]."""

    def __init__(
        self,
        config: FaultMonitorConfig,
        period: float,
        speed_cap: float = math.inf,
        tracking_lag: float = 0.0,
    ):
        self.config = config
        self.period = period
        self.tracking_lag = tracking_lag
        self.speed_limit = speed_cap * config.overspeed_factor
        self._speed_leak = math.exp(-period / config.overspeed_time_constant)
        self._leak = math.exp(-period / config.divergence_time_constant)
        self._threshold = np.where(_PRISMATIC, config.divergence_m, config.divergence_rad)

    def motion_faults(
        self, state: MonitorState, q: np.ndarray, previous_qdot: np.ndarray, guided_tools=None
    ):
        """Frozen measurements, divergence and overspeed from the measurement ``q`` (finite,
        19), the command held since the last tick and the hand-guided tools' positions
        (``{side: p_W}``). Returns (faults {kind: detail}, updated fields)."""
        faults = {}
        before = {side: (p, v) for side, p, v in state.tools}
        tools = []
        for side, p in sorted((guided_tools or {}).items()):
            speed = 0.0
            if side in before:
                p0, v0 = before[side]
                raw = float(np.linalg.norm(p - p0)) / self.period
                speed = self._speed_leak * v0 + (1.0 - self._speed_leak) * raw
                if speed > self.speed_limit:
                    faults["overspeed"] = (
                        f"{side} tool at {speed:.3f} m/s (low-passed), over "
                        f"{self.speed_limit:.3f} m/s"
                    )
            tools.append((side, p.copy(), speed))
        tools = tuple(tools)
        if state.q_previous is None:
            return faults, {"q_previous": q.copy(), "tools": tools}
        cfg = self.config
        # Leaky integrals of what was commanded over the last tick and what was measured.
        commanded, measured, excess, worst, fastest, unchanged = _divergence(
            self._leak,
            state.commanded,
            state.measured,
            state.q_previous,
            q,
            previous_qdot,
            self.period,
            self._threshold,
            self.tracking_lag,
        )
        moving = fastest > cfg.frozen_min_rate
        frozen = state.frozen_ticks
        if unchanged and (moving or frozen >= cfg.frozen_ticks):
            frozen += 1
        else:
            frozen = 0
        if frozen >= cfg.frozen_ticks:
            faults["frozen_measurements"] = (
                f"joint positions unchanged for {frozen} ticks while commanding motion"
            )
        # Hysteresis: an active divergence clears below half its threshold.
        diverging = any(kind in ("overpowered", "blocked") for kind, _ in state.active)
        if excess[worst] > (0.5 if diverging else 1.0) and frozen < cfg.frozen_ticks:
            j = worst
            beyond = abs(measured[j]) > abs(commanded[j]) or measured[j] * commanded[j] < 0
            kind = "overpowered" if beyond else "blocked"
            faults[kind] = (
                f"{COMMANDED_VELOCITIES[j]}: commanded {commanded[j]:+.4f}, measured "
                f"{measured[j]:+.4f} "
                f"(leaky integrals over {self.config.divergence_time_constant} s)"
            )
        return faults, {
            "q_previous": q.copy(),
            "frozen_ticks": frozen,
            "commanded": commanded,
            "measured": measured,
            "tools": tools,
        }

    def update(
        self,
        state: MonitorState,
        t: float,
        faults: dict[str, str],
        guided_wrench_norm: float,
        **fields,
    ) -> tuple[MonitorState, list[FaultEvent], bool]:
        """The next state, this tick's events and whether the protective stop holds, from the
        faults found this tick and the largest force [N] on a hand-guided tool."""
        events = []
        before = dict(state.active)
        for kind in FAULT_KINDS:
            if kind in faults and kind not in before:
                events.append(FaultEvent(t, "fault", kind, faults[kind]))
            elif kind in before and kind not in faults:
                events.append(FaultEvent(t, "fault_cleared", kind))
        active = tuple((k, faults[k]) for k in FAULT_KINDS if k in faults)
        clear_since = state.clear_since
        if active:
            clear_since = math.nan
        elif math.isnan(clear_since):
            clear_since = t
        cfg = self.config
        if active:
            stopped = True
        elif state.stopped:
            waited = t - clear_since >= cfg.resume_delay - 1e-9
            stopped = not (waited and guided_wrench_norm < cfg.release_force)
        else:
            stopped = False
        if stopped and not state.stopped:
            events.append(FaultEvent(t, "protective_stop", detail=", ".join(k for k, _ in active)))
        elif state.stopped and not stopped:
            events.append(FaultEvent(t, "resume"))
        new = MonitorState(
            active=active,
            stopped=stopped,
            clear_since=clear_since,
            q_previous=fields.get("q_previous", state.q_previous),
            frozen_ticks=fields.get("frozen_ticks", state.frozen_ticks),
            commanded=fields.get("commanded", state.commanded),
            measured=fields.get("measured", state.measured),
            tools=fields.get("tools", state.tools),
        )
        return new, events, stopped


def input_faults(arrays: dict[str, np.ndarray], stale: bool) -> dict[str, str]:
    """``non_finite_input``, ``bad_mode`` and ``stale_state`` from this tick's inputs
    (``arrays`` by port name; a finite ``mode`` must be 0 or 1 per side)."""
    faults = {}
    if not np.isfinite(np.concatenate(list(arrays.values()))).all():
        bad = [name for name, a in arrays.items() if not np.isfinite(a).all()]
        faults["non_finite_input"] = "NaN or inf on " + ", ".join(bad)
    mode = arrays.get("mode")
    if mode is not None and np.isfinite(mode).all() and not np.all((mode == 0) | (mode == 1)):
        faults["bad_mode"] = f"mode {mode.tolist()}: expected 0 (autonomous) or 1 (guided)"
    if stale:
        faults["stale_state"] = "the station's state is stale (watchdog tripped)"
    return faults


__all__ = [
    "FAULT_KINDS",
    "FaultEvent",
    "FaultMonitor",
    "MonitorState",
    "input_faults",
    "measured_rates",
]
