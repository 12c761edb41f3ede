"""The harvest FSM (Figure 3) against scripted perception, motions and contacts."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from canopies_drake.experiment_config import HarvestConfig
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.perception_config import PerceptionConfig
from canopies_drake.robot_config import load_robot_config
from canopies_drake.station_config import BunchConfig
from canopies_drake.systems.harvest_fsm import HarvestFSM, Phase, approach_pose, wrist_view_pose
from canopies_drake.systems.perception import (
    CAMERA_FRAMES,
    Detection,
    ScriptedBunch,
    ScriptedPerception,
    grasp_point_above,
)

SIDES = ("left", "right")
HOME_B = {
    "left": (np.array([0.48, 0.4, 1.2]), np.array([0.5, 0.5, 0.5, 0.5])),
    "right": (np.array([0.48, -0.4, 1.2]), np.array([0.5, -0.5, 0.5, -0.5])),
}
TOP = [-0.1, 0.8, 1.7]
G = np.add(TOP, [0.0, 0.0, -0.03])
TORSO_B = [-0.25, 0.0, 1.0]


class Rig:
    """FSM + scripted perception; the test plays the arms (motions finish after ``motion``
    seconds, the tool then at the motion's last waypoint) and the F/T filters (``contact``).
    ``perception`` replaces the scripted table's detector."""

    def __init__(self, table, config=None, motion=0.3, perception=None):
        builder = DiagramBuilder()
        self.fsm = builder.AddSystem(HarvestFSM(config or HarvestConfig(), HOME_B, TORSO_B))
        perception = builder.AddSystem(
            perception or ScriptedPerception(table, PerceptionConfig(latency=0.1))
        )
        builder.Connect(
            self.fsm.GetOutputPort("perception_request"),
            perception.GetInputPort("perception_request"),
        )
        builder.Connect(perception.GetOutputPort("detections"), self.fsm.GetInputPort("detections"))
        builder.Connect(
            perception.GetOutputPort("detections_request_id"),
            self.fsm.GetInputPort("detections_request_id"),
        )
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        c = self.fsm.GetMyContextFromRoot(self.context)
        self.fsm.GetInputPort("joint_position_measured").FixValue(c, np.zeros(19))
        self.tcp = {s: RigidTransform(HOME_B[s][0]) for s in SIDES}
        self.X = {
            s: self.fsm.GetInputPort(f"X_WE_measured_{s}").FixValue(c, self.tcp[s]) for s in SIDES
        }
        self.done = {
            s: self.fsm.GetInputPort(f"segment_done_{s}").FixValue(c, [1.0, 0.0]) for s in SIDES
        }
        self.contact = {s: self.fsm.GetInputPort(f"contact_{s}").FixValue(c, [0.0]) for s in SIDES}
        self.motion = motion
        self.pending = {}
        self.sim = Simulator(self.diagram, self.context)
        self.sim.Initialize()

    def out(self, name):
        return self.fsm.GetOutputPort(name).Eval(self.fsm.GetMyContextFromRoot(self.context))

    def phase(self):
        return Phase(int(self.out("fsm_phase")[0]))

    def run(self, seconds, until=None):
        end = self.context.get_time() + seconds
        while self.context.get_time() < end - 1e-9:
            t = self.context.get_time()
            for s in SIDES:
                goal = self.out(f"goal_{s}")
                if goal.request_id and self.pending.get(s, (0,))[0] != goal.request_id:
                    self.pending[s] = (goal.request_id, t + self.motion)
                    self.done[s].GetMutableData().set_value(np.array([0.0, 0.0]))
                rid, due = self.pending.get(s, (0, np.inf))
                if t >= due:
                    self.done[s].GetMutableData().set_value(np.array([1.0, float(rid)]))
                    if goal.request_id == rid and goal.waypoints:
                        p, quat = goal.waypoints[-1]
                        self.tcp[s] = RigidTransform(Quaternion(np.asarray(quat)), np.asarray(p))
                        self.X[s].GetMutableData().set_value(self.tcp[s])
                    self.pending[s] = (rid, np.inf)
            self.sim.AdvanceTo(t + 0.02)
            if until is not None and self.phase() == until:
                return True
        return until is None

    def kinds(self):
        return [(e.kind, e.phase) for e in self.out("events")]

    def set_contact(self, side, value):
        self.contact[side].GetMutableData().set_value(np.array([float(value)]))


def visible(confidence=0.97):
    return {"bunch_a": (tuple(G), confidence)}


def phases(events):
    return [p for _, p in events]


def test_autonomous_branch_harvests_a_visible_bunch():
    rig = Rig({"head": visible()})
    assert rig.run(20.0, until=Phase.DONE)
    events = rig.kinds()
    assert phases(events) == [
        "detect_head",
        "pre_grasp",
        "grasp",
        "close_gripper",
        "cut",
        "pre_release",
        "release",
        "open_gripper",
        "home",
        "detect_head",
        "detect_head",  # no bunch left: it looks twice more (detect_attempts = 3)
        "detect_head",
        "done",
    ]
    assert events[-3:] == [("look_again", "detect_head")] * 2 + [("no_bunch_left", "done")]
    assert ("grasp", "cut") in events and ("cut", "pre_release") in events
    assert ("release", "home") in events and ("no_bunch_left", "done") in events
    # The grasp goal is the detected peduncle, approached horizontally from the torso.
    pre = [e for e in rig.out("events") if e.phase == "pre_grasp"][0]
    np.testing.assert_allclose(dict(pre.detail)["peduncle"], G)


def test_a_row_that_looks_empty_ends_only_after_three_looks():
    # A detector that sees nothing: the row ends after exactly detect_attempts looks, each an
    # event (a rendered detector's misses, perception_model.miss_probability, are per look).
    rig = Rig({"head": {}})
    assert rig.run(20.0, until=Phase.DONE)
    kinds = rig.kinds()
    assert [k for k, _ in kinds].count("look_again") == 2 and kinds[-1][0] == "no_bunch_left"
    assert "pre_grasp" not in phases(kinds)


def test_autonomous_branch_commands_the_tools_and_the_arm_in_order():
    rig = Rig({"head": visible()})
    assert rig.run(5.0, until=Phase.CLOSE_GRIPPER)
    assert list(rig.out("tool_command_left")) == [1.0, 0.0]  # bunch at +y: the left arm
    assert rig.run(2.0, until=Phase.CUT)
    assert list(rig.out("tool_command_left")) == [1.0, 1.0]
    assert rig.run(2.0, until=Phase.PRE_RELEASE)
    assert np.isnan(rig.out("payload_mass_added_left")[0])  # the filter weighs the bunch
    assert rig.run(5.0, until=Phase.OPEN_GRIPPER)
    assert list(rig.out("tool_command_left")) == [0.0, 0.0]
    assert list(rig.out("tool_command_right")) == [0.0, 0.0]


def test_wrist_camera_retry_finds_the_peduncle():
    rig = Rig({"head": visible(0.3), "left_wrist": visible(0.95)})
    assert rig.run(10.0, until=Phase.PRE_GRASP)
    assert phases(rig.kinds())[:4] == ["detect_head", "move_to_view", "detect_wrist", "pre_grasp"]
    assert rig.out("perception_request").camera == "left_wrist"


def test_semi_autonomous_branch_asks_the_human_and_returns_after_3_s_without_contact():
    rig = Rig({"head": visible(0.3), "left_wrist": visible(0.5)})
    assert rig.run(10.0, until=Phase.GUIDED)
    assert list(rig.out("mode")) == [1.0, 0.0] and list(rig.out("help_request")) == [1.0, 0.0]
    rig.run(2.0)
    assert rig.phase() == Phase.GUIDED  # no contact yet: keeps waiting
    # A wrench transient as the arm settles, the tool unmoved: not the operator's hand.
    rig.set_contact("left", 1)
    rig.run(0.2)
    rig.set_contact("left", 0)
    rig.run(4.0)
    assert rig.phase() == Phase.GUIDED
    # The operator grabs the tool, guides it there and lets go.
    rig.set_contact("left", 1)
    here = RigidTransform([0.1, 0.7, 1.65])
    rig.X["left"].GetMutableData().set_value(here)
    rig.run(1.0)
    rig.set_contact("left", 0)
    released = rig.context.get_time()
    assert rig.run(5.0, until=Phase.CLOSE_GRIPPER)
    waited = rig.context.get_time() - released
    assert 3.0 <= waited < 3.2
    assert list(rig.out("mode")) == [0.0, 0.0] and rig.out("help_request")[0] == 0.0
    goal = rig.out("goal_left")
    assert goal.from_measured
    np.testing.assert_allclose(goal.waypoints[0][0], here.translation())
    kinds = [k for k, _ in rig.kinds()]
    order = [kinds.index(k) for k in ("help_request", "guided_end")]
    assert order == sorted(order)
    assert rig.run(20.0, until=Phase.DONE)
    kinds = [k for k, _ in rig.kinds()]
    assert [k for k in kinds if k in ("help_request", "guided_end", "grasp", "cut", "release")] == [
        "help_request",
        "guided_end",
        "grasp",
        "cut",
        "release",
    ]


def test_timeouts_have_defined_outcomes():
    # No answer from perception at all: the machine ends.
    rig = Rig({}, HarvestConfig(perception_timeout=0.5))
    assert rig.run(3.0, until=Phase.DONE)
    # The head camera sees nothing: nothing to harvest.
    assert rig.kinds()[-1] == ("no_bunch_left", "done")
    # A motion that never finishes: the bunch is abandoned and the arm goes home.
    rig = Rig({"head": visible()}, HarvestConfig(motion_timeout=1.0), motion=np.inf)
    assert rig.run(3.0, until=Phase.HOME)
    assert ("motion_timeout", "home") in rig.kinds()
    # Guided, but nobody comes: asked again once (the request drops for an update, an edge the
    # operator sees), then the bunch is skipped and the arm goes home.
    rig = Rig({"head": visible(0.3), "left_wrist": visible(0.3)}, HarvestConfig(guided_timeout=1.0))
    assert rig.run(10.0, until=Phase.HOME)
    kinds = [k for k in rig.kinds() if k[0] != "transition"]
    assert kinds == [
        ("help_request", "ask_human"),
        ("guided_timeout", "ask_human"),
        ("help_request", "ask_human"),
        ("guided_timeout", "home"),
    ]
    skipped = [e for e in rig.out("events") if e.kind == "guided_timeout"][-1]
    assert dict(skipped.detail) == {"bunch_skipped": True}
    assert list(rig.out("mode")) == [0.0, 0.0]


def test_a_guided_phase_that_saw_contact_still_times_out():
    """The operator touches the tool and never lets go (or a biased sensor feels contact
    forever): the guided phase ends all the same, after help_attempts requests."""
    config = HarvestConfig(guided_timeout=1.0, help_attempts=3)
    rig = Rig({"head": visible(0.3), "left_wrist": visible(0.3)}, config)
    rig.run(0.5)
    rig.contact["left"].GetMutableData().set_value([1.0])
    assert rig.run(10.0, until=Phase.HOME)
    kinds = [k for k, _ in rig.kinds()]
    assert kinds.count("help_request") == 3 and kinds[-1] == "guided_timeout"


def test_every_transition_is_a_timestamped_event():
    rig = Rig({"head": visible()})
    rig.run(20.0, until=Phase.DONE)
    times = [e.time for e in rig.out("events")]
    assert times == sorted(times) and times[-1] > 0
    assert all(isinstance(e.as_dict()["time"], float) for e in rig.out("events"))


@pytest.mark.parametrize("y, side", [(0.8, "left"), (-0.8, "right")])
def test_the_arm_on_the_bunch_side_is_used(y, side):
    g = (G[0], y, G[2])
    rig = Rig({"head": {"bunch_a": (g, 0.97)}})
    assert rig.run(5.0, until=Phase.PRE_GRASP)
    assert rig.out("goal_" + side).request_id == 2  # 1 was the start-up hold
    assert BunchConfig  # the scripted table stands in for the vineyard's bunches


def test_the_head_keeps_its_heading_in_world_when_the_base_and_torso_turn():
    rig = Rig({}, HarvestConfig(head_position=[0.2, 0.5]))
    q = rig.fsm.GetInputPort("joint_position_measured")
    c = rig.fsm.GetMyContextFromRoot(rig.context)
    q.FixValue(c, np.r_[0.0, 0.0, 0.1, -0.05, np.zeros(15)])  # heading 0.05 rad at the first update
    rig.run(0.1)
    np.testing.assert_allclose(rig.out("head_position_command"), [0.2, 0.5])
    # The controller turns the base +0.6 rad and the torso -0.2: the head pans -0.4.
    q.FixValue(c, np.r_[0.3, 0.1, 0.7, -0.25, np.zeros(15)])
    rig.run(0.1)
    np.testing.assert_allclose(rig.out("head_position_command"), [-0.2, 0.5])


# --- Wrist-camera viewpoints ---------------------------------------------------------------------

VIEWS = [[0.0, 0.0], [0.0, 20.0], [30.0, 0.0], [-30.0, 0.0], [0.0, -15.0]]


def view_goals(rig):
    """(view index, TCP goal position) of each move_to_view the FSM entered, in order."""
    goals = []
    for e in rig.out("events"):
        if e.phase == "move_to_view" and e.kind == "transition":
            goals.append(dict(e.detail)["view"])
    return goals


class SeenFrom(ScriptedPerception):
    """Scripted head answer; the left wrist camera finds the peduncle only when the tool is at
    one of ``poses`` (TCP positions), and sees it at confidence 0.3 elsewhere."""

    def __init__(self, rig_tcp, head_confidence, poses, aim=G):
        super().__init__({"head": {"bunch_a": (tuple(aim), head_confidence)}}, PERCEPTION)
        self._tcp, self._poses = rig_tcp, [np.asarray(p) for p in poses]

    def _detect(self, context, request):
        if request.camera == "head":
            return super()._detect(context, request)
        at = self._tcp()
        found = any(np.linalg.norm(at - p) < 1e-6 for p in self._poses)
        confidence = 0.97 if found else 0.3
        return [
            Detection(
                "bunch_a",
                G - [0, 0, 0.13],
                G,
                confidence,
                request.camera,
                request.request_id,
                context.get_time(),
                found,
            )
        ]


PERCEPTION = PerceptionConfig(latency=0.1)


def view_tcp(k, config=None, aim=G):
    config = config or HarvestConfig(views=VIEWS)
    azimuth, elevation = config.views[k]
    p, _, _ = wrist_view_pose(
        aim, TORSO_B, azimuth, elevation, config.view_distance, config.wrist_camera_T
    )
    return p


def rig_seeing_from(views_found, config=None, head_confidence=0.3, motion=0.3):
    config = config or HarvestConfig(views=VIEWS)
    holder = {}
    perception = SeenFrom(
        lambda: holder["rig"].tcp["left"].translation(),
        head_confidence,
        [view_tcp(k, config) for k in views_found],
    )
    rig = holder["rig"] = Rig(None, config, motion=motion, perception=perception)
    return rig


def test_wrist_viewpoints_are_tried_in_order_and_the_first_that_finds_the_peduncle_wins():
    rig = rig_seeing_from(views_found=[2, 3])
    assert rig.run(20.0, until=Phase.PRE_GRASP)
    assert view_goals(rig) == [0, 1, 2]  # view 3 would find it too: never tried
    assert phases(rig.kinds()) == ["detect_head"] + ["move_to_view", "detect_wrist"] * 3 + [
        "pre_grasp"
    ]
    pre = [e for e in rig.out("events") if e.phase == "pre_grasp"][0]
    assert dict(pre.detail)["camera"] == "wrist" and dict(pre.detail)["view"] == 2
    assert "help_request" not in [k for k, _ in rig.kinds()]
    # Each failed view reports what the wrist camera saw.
    moves = [dict(e.detail) for e in rig.out("events") if e.phase == "move_to_view"]
    assert [m.get("confidence") for m in moves] == [0.3, 0.3, 0.3]
    assert moves[0]["views_reachable"] == [0, 1, 2, 3, 4]
    assert rig.run(20.0, until=Phase.DONE)
    assert ("release", "home") in rig.kinds()


class MissesFirst(SeenFrom):
    """:class:`SeenFrom`, but the wrist detector misses the bunch (reports nothing) the first
    ``misses`` times it looks from a viewpoint that would find it."""

    def __init__(self, *args, misses=1, **kwargs):
        super().__init__(*args, **kwargs)
        self.misses = misses

    def _detect(self, context, request):
        detections = super()._detect(context, request)
        if request.camera != "head" and detections[0].peduncle_found and self.misses > 0:
            self.misses -= 1
            return []
        return detections


def test_a_wrist_detection_that_misses_the_bunch_looks_again_from_the_same_viewpoint():
    """A detector misses a bunch now and then (``perception_model.miss_probability``): one
    miss at the only viewpoint that sees the peduncle must not send the robot on (field run
    21 asked for help so). Two looks more at most (``detect_attempts`` 3 in all)."""
    config = HarvestConfig(views=VIEWS)
    holder = {}
    tcp = [view_tcp(2, config)]
    for misses, found in ((2, True), (3, False)):
        perception = MissesFirst(
            lambda: holder["rig"].tcp["left"].translation(), 0.3, tcp, misses=misses
        )
        rig = holder["rig"] = Rig(None, config, perception=perception)
        assert rig.run(20.0, until=Phase.PRE_GRASP) == found
        again = [dict(e.detail) for e in rig.out("events") if e.kind == "look_again"]
        assert again == [{"look": 1, "view": 2}, {"look": 2, "view": 2}]
        if not found:  # three misses: the next viewpoint
            assert view_goals(rig)[:4] == [0, 1, 2, 3]


def test_the_gripper_is_closed_while_the_wrist_camera_looks_and_open_to_grasp_or_be_guided():
    """Open fingers reach into the wrist camera's view of the peduncle (0.49 where closed
    ones gave 1.0 in field run 21)."""
    rig = rig_seeing_from(views_found=[1])
    assert rig.run(10.0, until=Phase.DETECT_WRIST)
    assert list(rig.out("tool_command_left")) == [1.0, 0.0]
    assert rig.run(10.0, until=Phase.PRE_GRASP)
    assert list(rig.out("tool_command_left")) == [0.0, 0.0]
    helped = rig_seeing_from(views_found=[])
    assert helped.run(20.0, until=Phase.GUIDED)
    assert list(helped.out("tool_command_left")) == [0.0, 0.0]


def test_each_viewpoint_aims_the_wrist_camera_at_the_peduncle_from_view_distance():
    config = HarvestConfig(views=VIEWS)
    for azimuth, elevation in VIEWS:
        p, quat, v = wrist_view_pose(
            G, TORSO_B, azimuth, elevation, config.view_distance, config.wrist_camera_T
        )
        R = RotationMatrix(Quaternion(quat)).matrix()
        p_camera = p + R @ config.wrist_camera_T
        np.testing.assert_allclose(p_camera + config.view_distance * R[:, 2], G, atol=1e-12)
        np.testing.assert_allclose(R[:, 2], v, atol=1e-12)
        assert abs(R[2, 0]) < 1e-12  # TCP x horizontal, as in the approach
        # Elevation > 0: above, looking down; azimuth > 0: the line of sight turned toward
        # the base's forward axis (+x here).
        straight = np.array([G[0] - TORSO_B[0], G[1] - TORSO_B[1]])
        straight /= np.linalg.norm(straight)
        assert np.degrees(np.arcsin(-v[2])) == pytest.approx(elevation)
        cross = v[0] * straight[1] - v[1] * straight[0]
        turn = np.degrees(np.arctan2(cross, v[:2] @ straight))
        assert turn == pytest.approx(azimuth)  # clockwise seen from above, for the left arm
    # The straight-on view is the approach's orientation.
    _, quat, _ = wrist_view_pose(G, TORSO_B, 0.0, 0.0, 0.4, config.wrist_camera_T)
    np.testing.assert_allclose(quat, approach_pose(G, TORSO_B)[0])
    # Mirror images for the two arms: the same azimuth turns both lines of sight forward.
    g_right = G * [1, -1, 1]
    _, _, v_left = wrist_view_pose(G, TORSO_B, 30.0, 0.0, 0.4, config.wrist_camera_T)
    _, _, v_right = wrist_view_pose(g_right, TORSO_B, 30.0, 0.0, 0.4, config.wrist_camera_T)
    np.testing.assert_allclose(v_right, v_left * [1, -1, 1], atol=1e-12)


def test_the_wrist_camera_frame_is_the_models():
    robot = load_robot_config()
    plant = RobotKinematics(robot).plant
    instance = plant.GetModelInstanceByName("canopies_robot")
    context = plant.CreateDefaultContext()
    for side in SIDES:
        T = plant.GetFrameByName(f"{side}_tcp", instance)
        C = plant.GetFrameByName(CAMERA_FRAMES[f"{side}_wrist"], instance)
        X_TC = C.CalcPose(context, T)
        np.testing.assert_allclose(X_TC.translation(), HarvestConfig().wrist_camera_T, atol=1e-6)
        np.testing.assert_allclose(X_TC.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-5)


def test_when_every_wrist_viewpoint_fails_the_robot_asks_for_help():
    rig = rig_seeing_from(views_found=[])
    assert rig.run(30.0, until=Phase.GUIDED)
    assert view_goals(rig) == [0, 1, 2, 3, 4]
    (help_event,) = [e for e in rig.out("events") if e.kind == "help_request"]
    assert "nor from any wrist viewpoint" in dict(help_event.detail)["reason"]
    assert list(rig.out("help_request")) == [1.0, 0.0]


def test_unreachable_viewpoints_are_skipped_and_with_none_the_robot_asks_at_once():
    # The looking-down view's TCP is 6.5 cm above the peduncle point (1.67 m): above 1.7 m.
    config = HarvestConfig(views=VIEWS, view_height=[0.9, 1.7])
    assert view_tcp(1, config)[2] > 1.7 > view_tcp(0, config)[2]
    rig = rig_seeing_from(views_found=[4], config=config)
    assert rig.run(30.0, until=Phase.PRE_GRASP)
    assert view_goals(rig) == [0, 2, 3, 4]
    first = [dict(e.detail) for e in rig.out("events") if e.phase == "move_to_view"][0]
    assert first["views_reachable"] == [0, 2, 3, 4]
    # Nothing within reach of the torso axis: help without moving to any viewpoint.
    rig = rig_seeing_from(views_found=[0], config=HarvestConfig(views=VIEWS, view_reach=0.3))
    assert rig.run(10.0, until=Phase.GUIDED)
    assert view_goals(rig) == []
    (help_event,) = [e for e in rig.out("events") if e.kind == "help_request"]
    assert "no wrist viewpoint reachable" in dict(help_event.detail)["reason"]


def test_a_view_motion_that_does_not_finish_moves_on_to_the_next_viewpoint():
    config = HarvestConfig(views=VIEWS[:3], motion_timeout=1.0)
    rig = rig_seeing_from(views_found=[0], config=config, motion=np.inf)
    assert rig.run(10.0, until=Phase.GUIDED)
    kinds = [k for k, _ in rig.kinds() if k != "transition"]
    assert kinds == ["view_timeout"] * 3 + ["help_request"]
    assert view_goals(rig) == [0, 1, 2]


def test_without_a_peduncle_pixel_the_views_aim_above_the_berries():
    p_bunch = G - [0.0, 0.0, 0.13] + [0.01, -0.02, -0.015]  # the head's estimate
    table = {"head": {"bunch_a": ScriptedBunch(None, 0.0, tuple(p_bunch))}}
    rig = Rig(table, HarvestConfig(views=VIEWS))
    assert rig.run(5.0, until=Phase.DETECT_WRIST)
    aim = grasp_point_above(p_bunch)
    np.testing.assert_allclose(aim, G + [0.01, -0.02, -0.015])
    p, quat = rig.out("goal_left").waypoints[-1]
    np.testing.assert_allclose(p, view_tcp(0, aim=aim), atol=1e-12)


def test_a_bunch_is_carried_to_the_box_turned_only_about_the_vertical():
    from canopies_drake.systems.harvest_fsm import carried_toward

    torso, box = np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.0, 0.8])
    # A grasp far along the row, the tool tilted 20 degrees down (a wrist viewpoint's pose).
    tilted = RotationMatrix.MakeZRotation(0.9) @ RotationMatrix.MakeYRotation(0.35)
    quat = tilted.ToQuaternion().wxyz()
    R0 = tilted.matrix()
    R = RotationMatrix(Quaternion(carried_toward(quat, box, torso))).matrix()
    # Turned about W's z only: every axis keeps its height, so the bunch keeps hanging ...
    np.testing.assert_allclose(R[2], R0[2], atol=1e-12)
    # ... and the TCP's z now heads from the torso to the box.
    heading = np.arctan2(R[1, 2], R[0, 2])
    assert heading == pytest.approx(np.arctan2(box[1] - torso[1], box[0] - torso[0]), abs=1e-12)
    q, _ = approach_pose([0.6, 0.8, 1.5], torso)  # a horizontal approach: the box's own
    np.testing.assert_allclose(carried_toward(q, box, torso), approach_pose(box, torso)[0])
