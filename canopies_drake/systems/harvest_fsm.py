"""The high-level layer (Section 5.2, Figure 3): the harvesting finite-state machine.

Autonomous branch: detect with the head camera; if a peduncle is found (confidence >= 0.9),
pre-grasp, grasp, close the gripper, cut, retract, pre-release over the box, release, open,
home, next bunch. Semi-autonomous branch: if the head camera sees the bunch but not its
peduncle, retry with the wrist camera from the viewpoints of ``config.views``, in order
(:func:`wrist_view_pose`): move the arm so that the wrist camera looks at the peduncle from
``view_distance`` away, straight on (along the horizontal line from the torso axis) or from
around a leaf (above, along the row either way, below), detect, and at the first viewpoint
whose detection finds the peduncle, grasp it from there. Only if every reachable viewpoint
fails (or none is reachable) ask the human (an event, spoken through ``espeak-ng`` by
:class:`Speaker` when installed), switch that arm to guided mode (hand-guiding, K_p = 0),
and once contact has been seen with the tool moved ``guided_min_travel`` from where the
guided phase began (the operator's hand, not a transient) and then no contact has lasted
``no_contact_time`` (3 s),
take the tool's current pose as the grasp pose and continue autonomously from the gripper
closing on; the operator takes the tool from the last viewpoint tried.

The aimed peduncle point is the head's estimate of it when it saw part of it, else the point
the vineyard's geometry puts above the berries it saw (:func:`grasp_point_above`).
A viewpoint is *reachable* when (1) its TCP goal lies within the workspace ``view_reach``
and ``view_height`` describe (horizontal distance from the torso axis, height above the
base: the envelope of the model's arms with the base parked, found with inverse kinematics),
checked before the arm moves, and (2) its motion ends within ``motion_timeout``: a view
motion that does not (event ``view_timeout``) moves on to the next viewpoint instead of
abandoning the bunch. An arm that stops short of a goal inside that workspace (a joint limit,
a safety task) still looks from where it stopped: the detection uses the camera's actual pose.

Every transition is an :class:`Event` with a time stamp, kept in the context's state and
available on the ``events`` output. Every phase has a timeout with a defined outcome: a
perception request that gets no answer or a motion that does not finish abandons the bunch
(event ``*_timeout`` with ``bunch_skipped``, bunch marked failed) and sends the arm home; a
guided phase that lasts ``guided_timeout`` (whether or not the operator ever touched the tool)
asks for help again, up to ``help_attempts`` requests for the bunch, and then skips it the same
way (``guided_timeout``); once ``detect_attempts`` head detections in a row (a detector misses
a bunch now and then; events ``look_again``) have found no bunch left to try, the machine ends
in ``done``. A wrist detection that does not report the bunch at all is made again from the
same viewpoint, up to ``detect_attempts`` looks (``look_again`` with its ``view``). The gripper
is closed while the wrist camera looks (open fingers reach into its view of the peduncle) and
opens again for the approach to the grasp or for the operator's guidance.

Grasp geometry: the tool approaches the peduncle horizontally, along the horizontal direction
from the torso axis to the bunch, fingers opening along the row (TCP x horizontal), so they
close around the hanging peduncle; the pre-grasp pose backs off ``pre_grasp_distance`` along
that approach. The bunch is carried in the same orientation, so it keeps hanging.

Gaze: ``head_position`` is [pan, tilt] at the robot's first update; the head sits on the torso,
so while the head camera detects (DETECT_HEAD), the pan command turns against the base and
torso and the camera keeps its heading in W, looking at the row it was aimed at:
pan = pan_0 − (yaw_base + yaw_torso − yaw_0). In every other phase the head holds the pan it
had when the detection ended and turns with the torso. A head that counter-rotated while the
arms work would be an obstacle that moves against the controller's own torso command: the
self-collision rows take the head as turning with the torso yaw, so with the gaze held the
controller turned the torso to clear a wrist from the head while the head turned back into it
(head-to-wrist margins of −1 to −1.5 mm in field runs).

.. code-block:: yaml

    name: harvest_fsm
    input_ports:
    - joint_position_measured       # 19 (base pose for the box and home)
    - X_WE_measured_left            # RigidTransform
    - X_WE_measured_right
    - segment_done_left             # 2: [done, request id] from the trajectory generator
    - segment_done_right
    - detections                    # list[Detection]
    - detections_request_id         # 1
    - contact_left                  # 1 (F/T filter)
    - contact_right
    output_ports:
    - goal_left                     # TrajectoryRequest
    - goal_right
    - mode                          # 2: per arm, 0 autonomous, 1 guided
    - tool_command_left             # 2: gripper closure, cutter closure
    - tool_command_right
    - head_position_command         # 2
    - perception_request            # PerceptionRequest
    - help_request                  # 2: [requested, side index]
    - payload_mass_added_left       # 4: [mass (NaN: weigh it), p_T]
    - payload_mass_added_right
    - fsm_phase                     # 2: [phase code, side index]
    - bunch                         # str: the bunch being worked on
    - events                        # tuple[Event, ...]
"""

import dataclasses
import enum
import math
import shutil
import subprocess
from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from canopies_drake.experiment_config import HarvestConfig
from canopies_drake.joint_order import SIDES
from canopies_drake.spatial import rotation_to_quaternion
from canopies_drake.systems import SharedWhenCopied
from canopies_drake.systems.perception import Detection, PerceptionRequest, grasp_point_above
from canopies_drake.trajectory import TrajectoryRequest


class Phase(enum.IntEnum):
    DETECT_HEAD = 0
    MOVE_TO_VIEW = 1
    DETECT_WRIST = 2
    ASK_HUMAN = 3
    GUIDED = 4
    PRE_GRASP = 5
    GRASP = 6
    CLOSE_GRIPPER = 7
    CUT = 8
    PRE_RELEASE = 9
    RELEASE = 10
    OPEN_GRIPPER = 11
    HOME = 12
    DONE = 13


#: The phases that wait for a trajectory to end (or ``motion_timeout``).
_MOTION_PHASES = (
    Phase.MOVE_TO_VIEW,
    Phase.PRE_GRASP,
    Phase.GRASP,
    Phase.PRE_RELEASE,
    Phase.RELEASE,
    Phase.HOME,
)


@dataclass(frozen=True)
class Event:
    """One FSM event: ``kind`` (``transition``, ``help_request``, ``grasp``, ``cut``,
    ``release``, ``*_timeout`` ...), the phase entered, and details."""

    time: float
    kind: str
    phase: str
    side: str = ""
    bunch: str = ""
    detail: tuple = ()

    def as_dict(self) -> dict:
        return {
            "time": self.time,
            "kind": self.kind,
            "phase": self.phase,
            "side": self.side,
            "bunch": self.bunch,
            **dict(self.detail),
        }


@dataclass(frozen=True)
class _State(SharedWhenCopied):
    """The machine's abstract state. It is replaced, never mutated, and owns its arrays (none
    is a view of an input's value), so a copy of it is the state itself: that spares Drake a
    deep copy of the growing event log at every update."""

    phase: Phase = Phase.DETECT_HEAD
    since: float = 0.0
    side: str = "left"
    bunch: str = ""
    grasp: tuple | None = None  # (p (3), quat (4)) of the TCP at the grasp
    perception_id: int = 0
    goal_ids: tuple = (0, 0)
    goals: tuple = (None, None)  # the TrajectoryRequest last sent per side
    waiting_id: int = 0  # the goal id whose completion the phase waits for
    tools: tuple = ((0.0, 0.0), (0.0, 0.0))
    modes: tuple = (0.0, 0.0)
    help: bool = False
    help_attempts: int = 0  # help requests made for the current bunch
    contact_seen: bool = False
    guided_from: tuple | None = None  # the TCP position when the guided phase began (W, m)
    no_contact_since: float = -1.0
    payloads: tuple = ((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0))
    finished: tuple = ()  # bunches harvested or given up
    events: tuple = ()
    gaze_yaw: float | None = None  # base + torso yaw at the first update [rad] (Gaze)
    head_hold: tuple | None = None  # the head command outside DETECT_HEAD (Gaze); None: gaze
    empty_looks: int = 0  # head detections in a row that found no bunch left
    view_looks: int = 0  # wrist detections from the current viewpoint that missed the bunch
    #: The reachable wrist viewpoints of the current bunch not yet tried: (index in
    #: config.views, TCP pose (p, quat)); the first is the one being tried.
    views: tuple = ()


def approach_pose(p_target: np.ndarray, p_torso: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP orientation (quaternion wxyz) approaching ``p_target`` horizontally from the torso
    axis, and that approach direction (z of the TCP, unit, in W)."""
    d = np.asarray(p_target, float)[:2] - np.asarray(p_torso, float)[:2]
    z = np.array([d[0], d[1], 0.0]) / max(np.linalg.norm(d), 1e-9)
    x = np.array([z[1], -z[0], 0.0])  # horizontal, across the approach: along the row
    y = np.cross(z, x)
    R = np.column_stack((x, y, z))
    return rotation_to_quaternion(R), z


def carried_toward(quat_wxyz, p_target, p_torso) -> np.ndarray:
    """The orientation ``quat_wxyz`` (wxyz) turned about W's z so that the TCP's z axis
    heads, horizontally, from ``p_torso`` to ``p_target``: a turn about the vertical keeps a
    held bunch hanging as it was. The box poses use it, so that a bunch grasped far along the
    row is not carried to the box with the arm twisted toward where it was picked (it left
    the tool 6 cm short of the release point, and the bunch beside the box, in field runs)."""
    R = RotationMatrix(Quaternion(np.asarray(quat_wxyz, float))).matrix()
    z = R[:, 2]
    if math.hypot(z[0], z[1]) < 1e-6:  # pointing straight up or down: no heading to turn
        return np.asarray(quat_wxyz, float)
    d = np.asarray(p_target, float)[:2] - np.asarray(p_torso, float)[:2]
    turn = math.atan2(d[1], d[0]) - math.atan2(z[1], z[0])
    return rotation_to_quaternion(RotationMatrix.MakeZRotation(turn).matrix() @ R)


def wrist_view_pose(
    p_target,
    p_torso,
    azimuth_deg: float,
    elevation_deg: float,
    distance: float,
    p_TC,
    forward=(1.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The TCP pose from which the wrist camera (optical centre at ``p_TC`` in the TCP frame
    T, optical axis T's z) looks at ``p_target`` from ``distance`` away.

    The line of sight v (camera to target, unit, W) is the horizontal direction from
    ``p_torso`` to ``p_target`` turned by ``azimuth_deg`` toward the horizontal ``forward``
    direction (the base's x axis in W) and tilted down by ``elevation_deg`` (> 0: from above).
    T's z is v and its x horizontal across it (as in :func:`approach_pose`), so the camera
    sits at p_target − distance v. Returns (p_WT, quaternion wxyz of R_WT, v).
    """
    d = np.asarray(p_target, float)[:2] - np.asarray(p_torso, float)[:2]
    heading = math.atan2(d[1], d[0])
    # Toward forward: clockwise for a target on forward's left, counter-clockwise on its right.
    left = forward[0] * d[1] - forward[1] * d[0] >= 0.0
    heading += math.radians(azimuth_deg) * (-1.0 if left else 1.0)
    e = math.radians(elevation_deg)
    v = np.array([math.cos(e) * math.cos(heading), math.cos(e) * math.sin(heading), -math.sin(e)])
    x = np.cross(v, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(v, x), v))
    p_C = np.asarray(p_target, float) - distance * v
    return p_C - R @ np.asarray(p_TC, float), rotation_to_quaternion(R), v


class HarvestFSM(LeafSystem):
    """The harvest state machine; see the module docstring.

    ``home_tcp_B`` maps each side to its home TCP pose (p (3), quat (4)) in the base frame B;
    ``torso_B`` is a point on the torso's yaw axis in B (the approach origin). Updates every
    ``config.period`` s.
    """

    def __init__(self, config: HarvestConfig, home_tcp_B: dict, torso_B):
        super().__init__()
        config.validate()
        self._config = config
        self._home_B = home_tcp_B
        self._torso_B = np.asarray(torso_B, float)
        # Per phase, what an update does there (motion phases: _step_motion; DONE: nothing).
        self._handlers = {
            Phase.DETECT_HEAD: self._step_detect,
            Phase.DETECT_WRIST: self._step_detect,
            Phase.ASK_HUMAN: self._step_ask_human,
            Phase.GUIDED: self._step_guided,
            Phase.CLOSE_GRIPPER: self._step_close_gripper,
            Phase.CUT: self._step_cut,
            Phase.OPEN_GRIPPER: self._step_open_gripper,
        }
        self._q = self.DeclareVectorInputPort("joint_position_measured", 19)
        self._X = {
            s: self.DeclareAbstractInputPort(
                f"X_WE_measured_{s}", AbstractValue.Make(RigidTransform())
            )
            for s in SIDES
        }
        self._done = {s: self.DeclareVectorInputPort(f"segment_done_{s}", 2) for s in SIDES}
        self._detections = self.DeclareAbstractInputPort(
            "detections",
            AbstractValue.Make([Detection("", np.zeros(3), None, 0.0, "", 0, 0.0, False)]),
        )
        self._detections_id = self.DeclareVectorInputPort("detections_request_id", 1)
        self._contact = {s: self.DeclareVectorInputPort(f"contact_{s}", 1) for s in SIDES}
        self._state = self.DeclareAbstractState(AbstractValue.Make(_State()))
        self._slot = int(self._state)  # the plain int, for the hot accessors
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._update)
        # Every output but the head command is a function of the state alone: declared so,
        # the servos and filters that read them at every plant step reuse one value per update.
        state = {self.abstract_state_ticket(self._state)}
        for i, s in enumerate(SIDES):
            self.DeclareAbstractOutputPort(
                f"goal_{s}",
                lambda: AbstractValue.Make(TrajectoryRequest()),
                lambda c, out, i=i: out.set_value(self._get(c).goals[i] or TrajectoryRequest()),
                state,
            )
            self.DeclareVectorOutputPort(
                f"tool_command_{s}",
                2,
                lambda c, out, i=i: out.SetFromVector(self._get(c).tools[i]),
                state,
            )
            self.DeclareVectorOutputPort(
                f"payload_mass_added_{s}",
                4,
                lambda c, out, i=i: out.SetFromVector(self._get(c).payloads[i]),
                state,
            )
        self.DeclareVectorOutputPort(
            "mode", 2, lambda c, out: out.SetFromVector(self._get(c).modes), state
        )
        self._head = np.array(config.head_position or [0.0, 0.0], float)
        self.DeclareVectorOutputPort(
            "head_position_command",
            2,
            self._calc_head,
            {self.abstract_state_ticket(self._state), self.input_port_ticket(self._q.get_index())},
        )
        self.DeclareAbstractOutputPort(
            "perception_request",
            lambda: AbstractValue.Make(PerceptionRequest(1, "head")),
            self._calc_request,
            state,
        )
        self.DeclareVectorOutputPort(
            "help_request",
            2,
            lambda c, out: out.SetFromVector(
                [float(self._get(c).help), float(SIDES.index(self._get(c).side))]
            ),
            state,
        )
        self.DeclareVectorOutputPort(
            "fsm_phase",
            2,
            lambda c, out: out.SetFromVector(
                [float(self._get(c).phase), float(SIDES.index(self._get(c).side))]
            ),
            state,
        )
        self.DeclareAbstractOutputPort(
            "bunch",
            lambda: AbstractValue.Make(""),
            lambda c, out: out.set_value(self._get(c).bunch),
            state,
        )
        self.DeclareAbstractOutputPort(
            "events",
            lambda: AbstractValue.Make(()),
            lambda c, out: out.set_value(self._get(c).events),
            state,
        )

    @property
    def config(self) -> HarvestConfig:
        return self._config

    # -- helpers --------------------------------------------------------------------------
    def _get(self, context) -> _State:
        return context.get_abstract_state(self._slot).get_value()

    def _calc_request(self, context, out):
        s = self._get(context)
        camera = "head" if s.phase <= Phase.MOVE_TO_VIEW else f"{s.side}_wrist"
        # Ids start at 1 (the initialization event's head request).
        out.set_value(PerceptionRequest(max(s.perception_id, 1), camera))

    def _base(self, context) -> RigidTransform:
        x, y, yaw = self._q.Eval(context)[:3]
        return RigidTransform(RollPitchYaw(0, 0, yaw), [x, y, 0.0])

    def _enter(
        self, s: _State, t: float, phase: Phase, kind: str = "transition", **changes
    ) -> _State:
        detail = tuple(changes.pop("detail", {}).items())
        s = dataclasses.replace(s, phase=phase, since=t, **changes)
        event = Event(t, kind, phase.name.lower(), s.side, s.bunch, detail)
        return dataclasses.replace(s, events=s.events + (event,))

    def _move(self, s: _State, side: str, waypoints, *, from_measured=False) -> _State:
        i = SIDES.index(side)
        ids = list(s.goal_ids)
        ids[i] += 1
        goals = list(s.goals)
        goals[i] = TrajectoryRequest(ids[i], list(waypoints), from_measured=from_measured)
        return dataclasses.replace(s, goal_ids=tuple(ids), goals=tuple(goals), waiting_id=ids[i])

    def _motion_done(self, context, s: _State) -> bool:
        done, rid = self._done[s.side].Eval(context)
        return done > 0.5 and int(rid) == s.waiting_id

    def _set_tool(self, s: _State, grip=None, cut=None) -> _State:
        i = SIDES.index(s.side)
        tools = list(s.tools)
        g, c = tools[i]
        tools[i] = (g if grip is None else grip, c if cut is None else cut)
        return dataclasses.replace(s, tools=tuple(tools))

    def _set_mode(self, s: _State, guided: bool) -> _State:
        modes = list(s.modes)
        modes[SIDES.index(s.side)] = 1.0 if guided else 0.0
        return dataclasses.replace(s, modes=tuple(modes))

    def _set_payload(self, s: _State, value) -> _State:
        payloads = list(s.payloads)
        payloads[SIDES.index(s.side)] = tuple(value)
        return dataclasses.replace(s, payloads=tuple(payloads))

    def _request_perception(self, s: _State) -> _State:
        return dataclasses.replace(s, perception_id=s.perception_id + 1)

    def _answer(self, context, s: _State):
        """The detections answering the pending perception request, or None."""
        if int(self._detections_id.Eval(context)[0]) != s.perception_id:
            return None
        return [d for d in self._detections.Eval(context) if d.request_id == s.perception_id]

    def _abandon(self, context, s: _State, t: float, kind: str) -> _State:
        s = dataclasses.replace(s, finished=s.finished + (s.bunch,), help=False)
        s = self._set_mode(s, False)
        s = self._set_tool(s, grip=0.0, cut=0.0)
        s = self._set_payload(s, (0.0, 0.0, 0.0, 0.0))
        s = self._move(s, s.side, [self._home_W(context, s.side)], from_measured=True)
        return self._enter(s, t, Phase.HOME, kind, detail={"bunch_skipped": True})

    def _moved_from(self, context, s: _State) -> float:
        """How far [m] the tool is from where the guided phase began."""
        p = self._X[s.side].Eval(context).translation()
        return float(np.linalg.norm(p - np.asarray(s.guided_from)))

    def _ask_help(self, s: _State, t: float, reason: str) -> _State:
        """A help request for the current bunch (the operator reacts to its rising edge), and
        the arm guided."""
        s = dataclasses.replace(
            s,
            help=True,
            help_attempts=s.help_attempts + 1,
            contact_seen=False,
            no_contact_since=-1.0,
            guided_from=None,
        )
        s = self._enter(s, t, Phase.ASK_HUMAN, "help_request", detail={"reason": reason})
        s = self._set_mode(self._set_tool(s, grip=0.0), True)
        return self._enter(s, t, Phase.GUIDED)

    def _home_W(self, context, side):
        p_B, q_B = self._home_B[side]
        X_WB = self._base(context)
        return X_WB @ np.asarray(p_B), self._rotate(X_WB, q_B)

    @staticmethod
    def _rotate(X_WB: RigidTransform, quat_B) -> np.ndarray:
        R = X_WB.rotation() @ RotationMatrix(Quaternion(np.asarray(quat_B, float)))
        return rotation_to_quaternion(R.matrix())

    def _grasp_poses(self, context, p_peduncle):
        torso_W = self._base(context) @ self._torso_B
        quat, z = approach_pose(p_peduncle, torso_W)
        p = np.array(p_peduncle, float)  # a copy: it goes into the state
        return (p - self._config.pre_grasp_distance * z, quat), (p, quat)

    # -- events ---------------------------------------------------------------------------
    def _initialize(self, context, state):
        # Both arms first hold where they are measured to be once running (on hardware the
        # first state message arrives after initialization, when the generator's own start
        # pose was taken).
        s = _State()
        for side in SIDES:
            s = self._move(s, side, [], from_measured=True)
        s = self._request_perception(dataclasses.replace(s, waiting_id=0))
        s = self._enter(s, context.get_time(), Phase.DETECT_HEAD)
        state.get_mutable_abstract_state(self._slot).set_value(s)

    def _heading(self, context) -> float:
        """Yaw of the torso (base yaw + torso yaw) in W [rad]."""
        q = self._q.Eval(context)
        return float(q[2] + q[3])

    def _gaze(self, context, s: _State) -> np.ndarray:
        """The head command that keeps the camera's heading in W (module docstring)."""
        head = self._head.copy()
        if s.gaze_yaw is not None:
            head[0] -= self._heading(context) - s.gaze_yaw
        return head

    def _calc_head(self, context, output):
        s = self._get(context)
        hold = s.head_hold is not None and s.phase != Phase.DETECT_HEAD
        output.SetFromVector(np.array(s.head_hold) if hold else self._gaze(context, s))

    def _update(self, context, state):
        s = self._get(context)
        t = context.get_time()
        if s.gaze_yaw is None:
            s = dataclasses.replace(s, gaze_yaw=self._heading(context))
        phase = s.phase
        s = self._step(context, s, t)
        if phase == Phase.DETECT_HEAD and s.phase != Phase.DETECT_HEAD:
            s = dataclasses.replace(s, head_hold=tuple(self._gaze(context, s)))
        state.get_mutable_abstract_state(self._slot).set_value(s)

    def _step(self, context, s: _State, t: float) -> _State:
        """One update: the current phase's handler (a phase without one waits: DONE)."""
        elapsed = t - s.since
        if s.phase in _MOTION_PHASES:
            return self._step_motion(context, s, t, elapsed)
        handler = self._handlers.get(s.phase)
        return s if handler is None else handler(context, s, t, elapsed)

    def _step_motion(self, context, s: _State, t: float, elapsed: float) -> _State:
        """A motion phase: its timeout, else on arrival the next phase's start."""
        c = self._config
        if elapsed > c.motion_timeout:
            if s.phase == Phase.HOME:
                return self._enter(s, t, Phase.DONE, "motion_timeout")
            if s.phase == Phase.MOVE_TO_VIEW:  # not reachable in time: the next viewpoint
                s = self._enter(s, t, Phase.MOVE_TO_VIEW, "view_timeout")
                return self._next_view(s, t, detail={})
            return self._abandon(context, s, t, "motion_timeout")
        if not self._motion_done(context, s):
            return s
        if s.phase == Phase.MOVE_TO_VIEW:
            s = self._request_perception(s)
            return self._enter(s, t, Phase.DETECT_WRIST, detail={"view": s.views[0][0]})
        if s.phase == Phase.PRE_GRASP:
            s = self._move(s, s.side, [s.grasp])
            return self._enter(s, t, Phase.GRASP)
        if s.phase == Phase.GRASP:
            s = self._set_tool(s, grip=1.0)
            return self._enter(s, t, Phase.CLOSE_GRIPPER)
        if s.phase == Phase.PRE_RELEASE:
            X_WB = self._base(context)
            p = X_WB @ np.asarray(c.box_release_B)
            quat = carried_toward(s.grasp[1], p, X_WB @ self._torso_B)
            s = self._move(s, s.side, [(p, quat)])
            return self._enter(s, t, Phase.RELEASE)
        if s.phase == Phase.RELEASE:
            s = self._set_tool(s, grip=0.0)
            return self._enter(s, t, Phase.OPEN_GRIPPER)
        # HOME: look for the next bunch.
        s = self._request_perception(s)
        return self._enter(s, t, Phase.DETECT_HEAD)

    def _step_detect(self, context, s: _State, t: float, elapsed: float) -> _State:
        """DETECT_HEAD and DETECT_WRIST: wait for the answer (or time out), then act on it."""
        c = self._config
        if s.phase == Phase.DETECT_HEAD and s.perception_id == 1:
            # Request 1 (at start-up) only warms the renderer up while the head turns to the
            # row; the first real detection is request 2, once the head has settled.
            if t < c.head_settle_time:
                return s
            return dataclasses.replace(self._request_perception(s), since=t)
        answer = self._answer(context, s)
        if answer is None:
            if elapsed > c.perception_timeout:
                if s.phase == Phase.DETECT_HEAD:
                    return self._enter(s, t, Phase.DONE, "perception_timeout")
                return self._abandon(context, s, t, "perception_timeout")
            return s
        if s.phase == Phase.DETECT_HEAD:
            return self._choose_bunch(context, s, t, answer)
        found = [d for d in answer if d.bunch == s.bunch and d.peduncle_found]
        if found:
            return self._start_grasp(context, s, t, found[0], "wrist", view=s.views[0][0])
        seen = [d.confidence for d in answer if d.bunch == s.bunch]
        looks = s.view_looks + 1
        if not seen and looks < c.detect_attempts:  # the detector missed the bunch: again
            s = dataclasses.replace(self._request_perception(s), view_looks=looks)
            detail = {"look": looks, "view": s.views[0][0]}
            return self._enter(s, t, Phase.DETECT_WRIST, "look_again", detail=detail)
        return self._next_view(s, t, detail={"confidence": float(max(seen, default=0.0))})

    def _step_ask_human(self, context, s: _State, t: float, elapsed: float) -> _State:
        """Asking again: the request dropped for one update."""
        return self._ask_help(s, t, "guided_timeout: asking again")

    def _step_guided(self, context, s: _State, t: float, elapsed: float) -> _State:
        """GUIDED: ask again or skip on timeout; else wait for the operator's contact and then
        ``no_contact_time`` without it, and take the tool's pose as the grasp (module
        docstring)."""
        c = self._config
        if elapsed > c.guided_timeout:
            if s.help_attempts < c.help_attempts:
                s = dataclasses.replace(s, help=False)  # an edge the operator sees
                return self._enter(s, t, Phase.ASK_HUMAN, "guided_timeout")
            return self._abandon(context, s, t, "guided_timeout")
        if s.guided_from is None:
            p = self._X[s.side].Eval(context).translation()
            s = dataclasses.replace(s, guided_from=tuple(p))
        if self._contact[s.side].Eval(context)[0] > 0.5:
            # A contact counts once the tool has been moved: a transient on the wrist as the
            # arm settles into guided mode is not the operator's hand.
            seen = s.contact_seen or self._moved_from(context, s) >= c.guided_min_travel
            return dataclasses.replace(s, contact_seen=seen, no_contact_since=-1.0)
        if not s.contact_seen:
            return s
        since = s.no_contact_since if s.no_contact_since >= 0 else t
        s = dataclasses.replace(s, no_contact_since=since)
        if t - since < c.no_contact_time:
            return s
        X = self._X[s.side].Eval(context)
        grasp = (X.translation().copy(), rotation_to_quaternion(X.rotation().matrix()))
        s = dataclasses.replace(s, grasp=grasp, help=False)
        s = self._set_mode(s, False)
        s = self._move(s, s.side, [grasp], from_measured=True)
        s = self._set_tool(s, grip=1.0)
        return self._enter(
            s, t, Phase.CLOSE_GRIPPER, "guided_end", detail={"no_contact_s": t - since}
        )

    def _step_close_gripper(self, context, s: _State, t: float, elapsed: float) -> _State:
        if elapsed < self._config.grip_time:
            return s
        s = self._set_tool(s, cut=1.0)
        return self._enter(s, t, Phase.CUT, "grasp")

    def _step_cut(self, context, s: _State, t: float, elapsed: float) -> _State:
        """After the cut: retract along the approach, then to over the box."""
        c = self._config
        if elapsed < c.cut_time:
            return s
        s = self._set_tool(s, cut=0.0)
        # The bunch's mass is unknown: the F/T filter weighs it (NaN) below the TCP.
        s = self._set_payload(s, (math.nan, 0.0, 0.0, 0.0))
        X_WB = self._base(context)
        p_pre = X_WB @ np.asarray(c.box_pre_release_B)
        p_grasp, quat = s.grasp
        torso_W = X_WB @ self._torso_B
        _, z = approach_pose(p_grasp, torso_W)
        retract = (p_grasp - c.pre_grasp_distance * z, quat)
        s = self._move(s, s.side, [retract, (p_pre, carried_toward(quat, p_pre, torso_W))])
        return self._enter(s, t, Phase.PRE_RELEASE, "cut")

    def _step_open_gripper(self, context, s: _State, t: float, elapsed: float) -> _State:
        if elapsed < self._config.release_time:
            return s
        s = self._set_payload(s, (0.0, 0.0, 0.0, 0.0))
        s = dataclasses.replace(s, finished=s.finished + (s.bunch,))
        s = self._move(s, s.side, [self._home_W(context, s.side)])
        return self._enter(s, t, Phase.HOME, "release")

    def _choose_bunch(self, context, s: _State, t: float, detections) -> _State:
        todo = [d for d in detections if d.bunch not in s.finished]
        if not todo:
            looks = s.empty_looks + 1
            if looks < self._config.detect_attempts:  # a detector misses now and then
                s = dataclasses.replace(self._request_perception(s), empty_looks=looks)
                return self._enter(s, t, Phase.DETECT_HEAD, "look_again", detail={"look": looks})
            return self._enter(s, t, Phase.DONE, "no_bunch_left", detail={"looks": looks})
        s = dataclasses.replace(s, empty_looks=0)
        X_WB = self._base(context)
        torso_W = X_WB @ self._torso_B
        d = min(todo, key=lambda d: np.linalg.norm(d.p_W_bunch[:2] - torso_W[:2]))
        p_B = X_WB.inverse() @ np.asarray(d.p_W_bunch)
        side = "left" if p_B[1] >= 0 else "right"
        s = dataclasses.replace(s, bunch=d.bunch, side=side)
        if d.peduncle_found:
            return self._start_grasp(context, s, t, d, "head")
        views = self._reachable_views(X_WB, torso_W, d)
        s = dataclasses.replace(s, views=views, help_attempts=0)
        detail = {
            "confidence": float(d.confidence),
            "camera": d.camera,
            "views_reachable": [k for k, _ in views],
        }
        return self._next_view(s, t, detail, first=True)

    def _reachable_views(self, X_WB: RigidTransform, torso_W, detection) -> tuple:
        """(index, TCP pose) of each viewpoint of config.views whose TCP goal is in the
        workspace (module docstring), aimed at the detection's peduncle point."""
        c = self._config
        if detection.p_W_peduncle is not None:
            target = np.asarray(detection.p_W_peduncle, float)
        else:
            target = grasp_point_above(detection.p_W_bunch)
        forward = X_WB.rotation().matrix()[:2, 0]
        base_z = X_WB.translation()[2]
        views = []
        for k, (azimuth, elevation) in enumerate(c.views):
            p, quat, _ = wrist_view_pose(
                target, torso_W, azimuth, elevation, c.view_distance, c.wrist_camera_T, forward
            )
            reach = np.linalg.norm(p[:2] - np.asarray(torso_W)[:2])
            height = p[2] - base_z
            if reach <= c.view_reach and c.view_height[0] <= height <= c.view_height[1]:
                views.append((k, (p, quat)))
        return tuple(views)

    def _next_view(self, s: _State, t: float, detail: dict, first: bool = False) -> _State:
        """Moves to the next untried viewpoint (the first of ``s.views`` when ``first``), or,
        with none left, asks for help."""
        views = s.views if first else s.views[1:]
        s = dataclasses.replace(s, views=views)
        if not views:
            s = dataclasses.replace(s, help_attempts=0)
            tried = "no wrist viewpoint reachable" if first else "nor from any wrist viewpoint"
            return self._ask_help(s, t, f"peduncle not found by the head camera, {tried}")
        k, pose = views[0]
        azimuth, elevation = self._config.views[k]
        # Open fingers reach into the wrist camera's view of the peduncle: closed while looking.
        s = dataclasses.replace(self._set_tool(s, grip=1.0), view_looks=0)
        s = self._move(s, s.side, [pose])
        detail = {**detail, "view": k, "view_deg": [float(azimuth), float(elevation)]}
        return self._enter(s, t, Phase.MOVE_TO_VIEW, detail=detail)

    def _start_grasp(self, context, s, t, detection, camera, view=None) -> _State:
        pre, grasp = self._grasp_poses(context, detection.p_W_peduncle)
        s = dataclasses.replace(self._set_tool(s, grip=0.0), grasp=grasp, views=())
        s = self._move(s, s.side, [pre])
        detail = {
            "camera": camera,
            "confidence": float(detection.confidence),
            "peduncle": [float(v) for v in detection.p_W_peduncle],
        }
        if view is not None:
            detail["view"] = view
        return self._enter(s, t, Phase.PRE_GRASP, detail=detail)


class Speaker(LeafSystem):
    """Speaks the FSM's help requests through ``espeak-ng`` when it is installed, once per
    request (its discrete state remembers the last request flag); silent otherwise. Speaking
    is started in the background and never blocks the simulation."""

    def __init__(
        self,
        period: float = 0.05,
        text: str = "I cannot find the peduncle. Please guide my arm to the point to cut.",
    ):
        super().__init__()
        self._help = self.DeclareVectorInputPort("help_request", 2)
        self._text = text
        self._command = shutil.which("espeak-ng")
        self._last = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

    def _update(self, context, state):
        requested = float(self._help.Eval(context)[0] > 0.5)
        if requested and not context.get_discrete_state(self._last).value()[0]:
            if self._command:
                subprocess.Popen(
                    [self._command, self._text],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
        state.get_mutable_vector(self._last).SetFromVector([requested])
