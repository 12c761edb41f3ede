"""The simulated human operator: hand-guides a tool when asked, or pushes it on a script.

Guided mode (Sections 5.2 and 6.2.2 of the paper): when perception fails the FSM asks for help;
the operator reacts after ``reaction_delay``, grabs the requested tool and pulls its centre point
T toward where it should be (the peduncle to cut, which the scenario knows) like a bounded
spring–damper,

    f = clip(k (p_target − p_WT) − c v_WT, |f| <= f_max),    τ = 0,

with v_WT the backward finite difference of p_WT between updates. A person pushes a tool with
roughly 5–20 N; with the defaults (k = 60 N/m, c = 20 N·s/m, f_max = 15 N) a still tool feels
the full 15 N from 25 cm away and less closer in. The operator lets go (zero wrench) once the
tool is aligned, |p_target − p_WT| < ``tolerance`` with speed < ``release_speed``, for
``release_hold`` without interruption, and stays off until a new help request.

Scripted mode (Section 6.1.2): a list of :class:`~canopies_drake.experiment_config.Push` windows,
applied whether or not help was asked, reproduces the lab test where the operator pushes the
right tool toward the other arm, the torso/head and the base; :func:`lab_push_sequence` builds
that sequence.

The configs, :class:`~canopies_drake.experiment_config.OperatorConfig` and ``Push``, are typed
scenario configs (the scenario's ``operator``, ``lab.operator`` and ``lab.pushes``).
"""

import math
from collections.abc import Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from canopies_drake.experiment_config import OperatorConfig, Push
from canopies_drake.joint_order import SIDES

__all__ = [
    "GUIDING",
    "IDLE",
    "RELEASED",
    "WAITING",
    "HumanOperator",
    "Push",  # re-exported: bench/safety_campaign.py, tests/integration import it from here
    "lab_push_sequence",
]

#: Phase codes of ``operator_state[0]``.
IDLE, WAITING, GUIDING, RELEASED = 0.0, 1.0, 2.0, 3.0

# Tick times are k·period in floating point; windows and delays compare with this slack.
_TIME_EPS = 1e-9


def lab_push_sequence(
    side: str = "right",
    directions: dict[str, object] | None = None,
    *,
    magnitude: float = 10.0,
    duration: float = 5.0,
    gap: float = 8.0,
    start: float = 20.0,
) -> list[Push]:
    """The lab test of Section 6.1.2: pushes of ``magnitude`` [N] on ``side``'s tool, each for
    ``duration`` [s], one per entry of ``directions`` (name → direction in W, any length), in
    the dict's order, the first at ``start`` [s] and each ``gap`` [s] after the previous one
    ends. The paper pushes toward the other arm (t ≈ 20 s), the torso/head (≈ 33 s) and the
    base (≈ 48 s), each for about 5 s, e.g. ``directions={"other_arm": p_other − p_T,
    "torso": p_torso − p_T, "base": [0, 0, −1]}``.
    """
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    if not directions:
        raise ValueError("directions: expected a mapping of names to 3-vectors in W")
    if not (magnitude >= 0 and duration > 0 and gap >= 0):
        raise ValueError("expected magnitude >= 0 N, duration > 0 s and gap >= 0 s")
    pushes = []
    t = start
    for name, direction in directions.items():
        d = np.asarray(direction, float)
        norm = np.linalg.norm(d) if d.shape == (3,) else 0.0
        if not norm > 0:
            raise ValueError(f"directions[{name!r}]: expected a nonzero [x, y, z], got {direction}")
        pushes.append(Push(t, t + duration, side, list(magnitude * d / norm)))
        t += duration + gap
    return pushes


class HumanOperator(LeafSystem):
    """The simulated operator's hands on the two tools.

    .. code-block:: yaml

        name: human_operator
        input_ports:
        - help_request
        - X_WE_measured_left
        - target_W_left
        - X_WE_measured_right
        - target_W_right
        output_ports:
        - wrench_external_W_left
        - wrench_external_W_right
        - operator_state

    (E is the frame ``{side}_tcp``.)

    * ``help_request`` (2, optional): [requested (1) or not (0), side index (0 left, 1 right)].
      A new request is a rising edge of ``requested``, or a change of side while requested; it
      restarts the sequence wait ``reaction_delay`` → guide → release. Dropping the request
      makes the operator let go at once (the FSM has taken the tool back). Unconnected: never.
    * ``X_WE_measured_{side}`` (abstract RigidTransform): the TCP pose; needed for the side being
      guided. A side's pose is sampled at every update while help is requested for it and
      from one update before a push ``toward_W`` on it until the push ends (the velocity
      estimate needs the previous sample), and not read otherwise; a side's first sample after
      a pause has no velocity estimate (v = 0), e.g. the first guided update with
      ``reaction_delay`` 0.
    * ``target_W_{side}`` (3, m): where the operator brings that tool; needed for the side
      being guided.
    * ``wrench_external_W_{side}`` (6): [f; τ] (N, N·m) in W, applied at the TCP: the guidance
      force (on the guided side only) plus every active scripted push on that side. Connect it
      to the station input of the same name.
    * ``operator_state`` (4): [phase, side index (−1 none), |p_target − p_WT| (m, NaN unless
      guiding), |guidance force| (N)]; phase 0 idle, 1 waiting (reaction delay), 2 guiding,
      3 released (see the module constants).

    Everything is computed at the periodic update (every ``period`` s, from t = 0) and held:
    the outputs are piecewise constant, depend on no input directly (no algebraic loop through
    the plant), and a push's window [t_start, t_end) is sampled on that grid.
    """

    def __init__(
        self,
        config: OperatorConfig | None = None,
        pushes: Sequence[Push] = (),
        period: float = 0.01,
    ):
        super().__init__()
        self._config = OperatorConfig() if config is None else config
        self._config.validate()
        if not period > 0:
            raise ValueError(f"period must be positive [s], got {period!r}")
        self._period = period
        self._pushes = list(pushes)
        for push in self._pushes:
            push.validate()
        self._push_wrenches = [
            (
                p.t_start,
                p.t_end,
                p.side,
                p.wrench(),
                np.asarray(p.toward_W, float) if p.toward_W else None,
            )
            for p in self._pushes
        ]

        # mode: phase, side, time the phase started, time aligned since (NaN: not aligned),
        # last sample of help_request (requested, side).
        self._mode = self.DeclareDiscreteState(BasicVector([IDLE, -1.0, 0.0, math.nan, 0.0, -1.0]))
        # Per side: previous TCP position [m] and its sample time [s] (NaN: no sample yet).
        self._previous = {
            side: self.DeclareDiscreteState(BasicVector([0.0, 0.0, 0.0, math.nan]))
            for side in SIDES
        }
        self._wrench = {side: self.DeclareDiscreteState(6) for side in SIDES}
        self._report = self.DeclareDiscreteState(BasicVector([IDLE, -1.0, math.nan, 0.0]))

        self._help = self.DeclareVectorInputPort("help_request", 2)
        self._measured, self._target = {}, {}
        for side in SIDES:
            self._measured[side] = self.DeclareAbstractInputPort(
                f"X_WE_measured_{side}", AbstractValue.Make(RigidTransform())
            )
            self._target[side] = self.DeclareVectorInputPort(f"target_W_{side}", 3)
        # State output ports: read in C++, no Python call per evaluation.
        for side in SIDES:
            self.DeclareStateOutputPort(f"wrench_external_W_{side}", self._wrench[side])
        self.DeclareStateOutputPort("operator_state", self._report)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    @property
    def config(self) -> OperatorConfig:
        return self._config

    @property
    def pushes(self) -> list[Push]:
        return list(self._pushes)

    def _read_request(self, context) -> tuple[bool, int]:
        if not self._help.HasValue(context):
            return False, -1
        requested, side = self._help.Eval(context).tolist()
        if requested < 0.5:
            return False, -1
        index = int(round(side))
        if index not in (0, 1):
            raise RuntimeError(f"help_request: side index must be 0 (left) or 1 (right): {side}")
        return True, index

    def _sample_tcps(self, context, discrete_state, needed: set) -> dict:
        """{side: (p_WT, v_WT)} for the connected sides in ``needed``; v is None on the first
        sample after a pause. The other sides' previous samples are forgotten."""
        t = context.get_time()
        tcps = {}
        for side in SIDES:
            if side not in needed:
                discrete_state.get_mutable_vector(self._previous[side]).SetAtIndex(3, math.nan)
                continue
            if not self._measured[side].HasValue(context):
                continue
            p = self._measured[side].Eval(context).translation()
            prev = discrete_state.get_mutable_vector(self._previous[side]).get_mutable_value()
            dt = t - prev[3]
            v = (p - prev[:3]) / dt if dt > 0 else None  # NaN prev time: dt is NaN, no estimate
            prev[:3], prev[3] = p, t
            tcps[side] = (p, v)
        return tcps

    def _guide(self, context, side, tcps, target=None):
        """(f, |e|, aligned) of the spring–damper on ``side``'s tool toward ``target`` (default:
        the ``target_W_{side}`` input)."""
        if side not in tcps:
            raise RuntimeError(f"HumanOperator: X_WE_measured_{side} must be connected to guide")
        if target is None and not self._target[side].HasValue(context):
            raise RuntimeError(f"HumanOperator: target_W_{side} must be connected to guide")
        cfg = self._config
        p, v = tcps[side]
        v = np.zeros(3) if v is None else v
        e = (self._target[side].Eval(context) if target is None else target) - p
        f = cfg.stiffness * e - cfg.damping * v
        # math.sqrt(x @ x): a third of np.linalg.norm's cost on a 3-vector, every update.
        norm = math.sqrt(f @ f)
        if norm > cfg.max_force:
            f *= cfg.max_force / norm
        distance = math.sqrt(e @ e)
        aligned = distance < cfg.tolerance and math.sqrt(v @ v) < cfg.release_speed
        return f, distance, aligned

    def _update(self, context, discrete_state):
        t = context.get_time()
        cfg = self._config
        mode = discrete_state.get_mutable_vector(self._mode).get_mutable_value()
        phase, side_index, t_phase, aligned_since, was_requested, was_side = mode
        requested, index = self._read_request(context)
        needed = {
            side
            for t_start, t_end, side, _, toward in self._push_wrenches
            if toward is not None and t_start - self._period - _TIME_EPS <= t < t_end - _TIME_EPS
        }
        if requested:
            needed.add(SIDES[index])
        tcps = self._sample_tcps(context, discrete_state, needed)
        if requested and (was_requested < 0.5 or index != int(was_side)):
            phase, side_index, t_phase = WAITING, index, t
        elif not requested:
            phase, side_index = IDLE, -1
        if phase == WAITING and t - t_phase >= cfg.reaction_delay - _TIME_EPS:
            phase, t_phase, aligned_since = GUIDING, t, math.nan

        wrenches = {side: np.zeros(6) for side in SIDES}
        distance, force = math.nan, 0.0
        if phase == GUIDING:
            side = SIDES[int(side_index)]
            f, distance, aligned = self._guide(context, side, tcps)
            if not aligned:
                aligned_since = math.nan
            elif math.isnan(aligned_since):
                aligned_since = t
            if aligned and t - aligned_since >= cfg.release_hold - _TIME_EPS:
                phase, t_phase = RELEASED, t
            else:
                wrenches[side][:3] = f
                force = math.sqrt(f @ f)
        for t_start, t_end, side, wrench, toward in self._push_wrenches:
            if t_start - _TIME_EPS <= t < t_end - _TIME_EPS:
                if toward is None:
                    wrenches[side] += wrench
                else:
                    wrenches[side][:3] += self._guide(context, side, tcps, toward)[0]

        mode[:] = [phase, side_index, t_phase, aligned_since, float(requested), index]
        for side in SIDES:
            discrete_state.get_mutable_vector(self._wrench[side]).SetFromVector(wrenches[side])
        discrete_state.get_mutable_vector(self._report).SetFromVector(
            [phase, side_index, distance, force]
        )
