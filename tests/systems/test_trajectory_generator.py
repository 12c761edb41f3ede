"""The trajectory generator in a diagram: it starts at the measured pose, reaches a request's
goal at the predicted time and reports it, restarts from the desired pose when interrupted,
and keeps its state in the context."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, LogVectorOutput

from canopies_drake.systems.trajectory_generator import TrajectoryGenerator
from canopies_drake.trajectory import MotionLimits, PoseTrajectory, TrajectoryRequest

PERIOD = 0.01
LOG_PERIOD = 0.002
X_MEASURED = {
    "left": RigidTransform(RollPitchYaw(0.2, -0.3, 1.0), [0.6, 0.3, 1.1]),
    "right": RigidTransform(RollPitchYaw(-0.1, 0.4, -0.8), [0.6, -0.3, 1.0]),
}


def quat(X: RigidTransform) -> np.ndarray:
    return X.rotation().ToQuaternion().wxyz()


def angle_between(q1, q2) -> float:
    return 2 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


def goal_quat(rpy) -> np.ndarray:
    return RollPitchYaw(*rpy).ToQuaternion().wxyz()


WAYPOINTS_1 = [
    (np.array([0.7, 0.3, 1.2]), goal_quat([0.0, 0.0, 1.3])),
    (np.array([0.75, 0.2, 1.2]), goal_quat([0.0, 0.3, 1.3])),
]
WAYPOINTS_2 = [(np.array([0.5, 0.4, 1.0]), goal_quat([0.5, 0.0, 0.5]))]


class Rig:
    """Generator with constant measured poses; goals as diagram inputs, left outputs logged."""

    def __init__(self, goal_left: TrajectoryRequest | None = None):
        builder = DiagramBuilder()
        self.gen = builder.AddSystem(TrajectoryGenerator(period=PERIOD))
        for side, X in X_MEASURED.items():
            source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X)))
            builder.Connect(
                source.get_output_port(), self.gen.GetInputPort(f"X_WE_measured_{side}")
            )
        if goal_left is None:
            builder.ExportInput(self.gen.GetInputPort("goal_left"), "goal_left")
        else:
            source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(goal_left)))
            builder.Connect(source.get_output_port(), self.gen.GetInputPort("goal_left"))
        self.loggers = {
            name: LogVectorOutput(self.gen.GetOutputPort(f"{name}_left"), builder, LOG_PERIOD)
            for name in ("pose_desired", "V_WE_desired", "segment_done")
        }
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.simulator.Initialize()

    def output(self, name, side="left"):
        gen_context = self.gen.GetMyContextFromRoot(self.context)
        return self.gen.GetOutputPort(f"{name}_{side}").Eval(gen_context)

    def log(self, name):
        log = self.loggers[name].FindLog(self.context)
        return log.sample_times(), log.data().T


def test_desired_pose_starts_at_the_measured_pose_and_holds_it():
    rig = Rig()
    for side, X in X_MEASURED.items():
        X_desired = rig.output("X_WE_desired", side)
        assert X_desired.IsNearlyEqualTo(X, 1e-12)
        pose = rig.output("pose_desired", side)
        assert np.allclose(pose[:3], X.translation()) and angle_between(pose[3:], quat(X)) < 1e-7
        assert not rig.output("V_WE_desired", side).any()
        assert not rig.output("A_WE_desired", side).any()
        assert np.array_equal(rig.output("segment_done", side), [1.0, 0.0])
    rig.simulator.AdvanceTo(0.5)
    assert rig.output("X_WE_desired", "left").IsNearlyEqualTo(X_MEASURED["left"], 1e-12)


def test_request_reaches_its_goal_at_the_predicted_time_and_reports_it():
    limits = MotionLimits(0.5, 1.0, 1.6, 3.2)
    rig = Rig(TrajectoryRequest(7, WAYPOINTS_1, limits))
    X0 = X_MEASURED["left"]
    predicted = PoseTrajectory(X0.translation(), quat(X0), WAYPOINTS_1, limits, t0=0.0)
    # The request's own (faster) limits are used: the default ones would take longer.
    slower = PoseTrajectory(X0.translation(), quat(X0), WAYPOINTS_1, MotionLimits(), t0=0.0)
    assert slower.end_time > predicted.end_time + 0.1
    end = predicted.end_time
    rig.simulator.AdvanceTo(end - 0.05)
    assert rig.output("segment_done")[0] == 0.0
    assert np.linalg.norm(rig.output("pose_desired")[:3] - WAYPOINTS_1[-1][0]) > 1e-4
    rig.simulator.AdvanceTo(end + PERIOD)
    pose = rig.output("pose_desired")
    assert np.allclose(pose[:3], WAYPOINTS_1[-1][0], atol=1e-12)
    assert angle_between(pose[3:], WAYPOINTS_1[-1][1]) < 1e-7
    assert np.array_equal(rig.output("segment_done"), [1.0, 7.0])
    # The logged reference is the predicted trajectory, and done flips exactly at its end.
    t, poses = rig.log("pose_desired")
    _, V = rig.log("V_WE_desired")
    _, done = rig.log("segment_done")
    for k in range(0, len(t), 25):
        p, q, V_k, _ = predicted.evaluate(t[k])
        assert np.allclose(poses[k, :3], p, atol=1e-12) and angle_between(poses[k, 3:], q) < 1e-7
        assert np.allclose(V[k], V_k, atol=1e-12)
    assert np.array_equal(done[:, 0], (t >= end).astype(float))
    assert np.array_equal(done[:, 1], np.where(t >= end, 7.0, 0.0))
    # The other arm got no request and stays put.
    assert rig.output("X_WE_desired", "right").IsNearlyEqualTo(X_MEASURED["right"], 1e-12)


def test_request_mid_motion_restarts_from_the_desired_pose():
    rig = Rig()
    goal = rig.diagram.GetInputPort("goal_left")
    goal.FixValue(rig.context, TrajectoryRequest(1, WAYPOINTS_1))
    X0 = X_MEASURED["left"]
    first = PoseTrajectory(X0.translation(), quat(X0), WAYPOINTS_1, t0=0.0)
    t_switch = 0.51  # the first update after the new value is fixed at 0.503
    assert first.segment_index(t_switch) == 0 and not first.done(t_switch)
    rig.simulator.AdvanceTo(0.503)
    goal.FixValue(rig.context, TrajectoryRequest(2, WAYPOINTS_2))
    p_s, q_s, V_s, _ = first.evaluate(t_switch)
    assert np.linalg.norm(V_s[:3]) > 0.1  # well under way
    second = PoseTrajectory(p_s, q_s, WAYPOINTS_2, t0=t_switch)
    rig.simulator.AdvanceTo(second.end_time + 0.1)

    t, poses = rig.log("pose_desired")
    for k in range(len(t)):
        reference = first if t[k] < t_switch else second
        p, q, _, _ = reference.evaluate(t[k])
        assert np.allclose(poses[k, :3], p, atol=1e-12) and angle_between(poses[k, 3:], q) < 1e-7
    # No pose jump at the switch: samples move at most v_max (ω_max) per log period.
    limits = MotionLimits()
    steps = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
    assert steps.max() <= limits.linear_velocity * LOG_PERIOD * 1.001
    q_steps = np.linalg.norm(np.diff(poses[:, 3:], axis=0), axis=1)
    assert q_steps.max() <= limits.angular_velocity * LOG_PERIOD
    assert np.allclose(poses[-1, :3], WAYPOINTS_2[-1][0], atol=1e-12)
    # Request 1 was never completed: the id stays 0 until request 2 ends.
    _, done = rig.log("segment_done")
    moving = (t > 0) & (t < second.end_time)
    assert not done[moving, 0].any() and not done[moving, 1].any()
    assert np.array_equal(done[-1], [1.0, 2.0])

    # Repeating the id keeps going; a new one after completion reports the last finished id.
    goal.FixValue(rig.context, TrajectoryRequest(2, WAYPOINTS_1))
    rig.simulator.AdvanceTo(second.end_time + 0.3)
    assert np.allclose(rig.output("pose_desired")[:3], WAYPOINTS_2[-1][0], atol=1e-12)
    goal.FixValue(rig.context, TrajectoryRequest(3, WAYPOINTS_1))
    rig.simulator.AdvanceTo(second.end_time + 0.5)
    assert np.array_equal(rig.output("segment_done"), [0.0, 2.0])


def test_contexts_are_independent():
    gen = TrajectoryGenerator(sides=("left",), period=PERIOD)
    contexts = [gen.CreateDefaultContext() for _ in range(2)]
    starts = [X_MEASURED["left"], RigidTransform([0.1, 0.2, 0.3])]
    for context, X in zip(contexts, starts, strict=True):
        gen.GetInputPort("X_WE_measured_left").FixValue(context, X)
    gen.GetInputPort("goal_left").FixValue(contexts[0], TrajectoryRequest(1, WAYPOINTS_1))
    simulators = [Simulator(gen, c) for c in contexts]
    for t in (0.3, 0.6, 0.9):
        for simulator in simulators:
            simulator.AdvanceTo(t)
    X_out = gen.GetOutputPort("X_WE_desired_left")
    assert X_out.Eval(contexts[1]).IsNearlyEqualTo(starts[1], 1e-12)
    first = PoseTrajectory(starts[0].translation(), quat(starts[0]), WAYPOINTS_1, t0=0.0)
    assert np.allclose(X_out.Eval(contexts[0]).translation(), first.evaluate(0.9)[0], atol=1e-12)

    # A clone taken mid-motion and sent elsewhere leaves the original on its way.
    clone = contexts[0].Clone()
    gen.GetInputPort("goal_left").FixValue(clone, TrajectoryRequest(5, WAYPOINTS_2))
    Simulator(gen, clone).AdvanceTo(5.0)
    simulators[0].AdvanceTo(5.0)
    assert np.allclose(X_out.Eval(clone).translation(), WAYPOINTS_2[-1][0], atol=1e-12)
    assert np.allclose(X_out.Eval(contexts[0]).translation(), WAYPOINTS_1[-1][0], atol=1e-12)


def test_measured_pose_is_read_only_at_initialization():
    gen = TrajectoryGenerator(sides=("right",), period=PERIOD)
    assert gen.num_input_ports() == 2 and gen.num_output_ports() == 5
    context = gen.CreateDefaultContext()
    port = gen.GetInputPort("X_WE_measured_right")
    port.FixValue(context, X_MEASURED["right"])
    simulator = Simulator(gen, context)
    simulator.AdvanceTo(0.1)
    port.FixValue(context, RigidTransform([1.0, 1.0, 1.0]))
    simulator.AdvanceTo(0.3)
    X_desired = gen.GetOutputPort("X_WE_desired_right").Eval(context)
    assert X_desired.IsNearlyEqualTo(X_MEASURED["right"], 1e-12)


def test_bad_construction_and_missing_measured_pose_are_reported():
    with pytest.raises(ValueError, match="sides"):
        TrajectoryGenerator(sides=("middle",))
    with pytest.raises(ValueError, match="period"):
        TrajectoryGenerator(period=0.0)
    gen = TrajectoryGenerator(sides=("left",))
    with pytest.raises(RuntimeError, match="X_WE_measured_left"):
        Simulator(gen).Initialize()


def test_malformed_request_names_the_port_and_the_request():
    gen = TrajectoryGenerator(sides=("left",))
    context = gen.CreateDefaultContext()
    gen.GetInputPort("X_WE_measured_left").FixValue(context, RigidTransform())
    bad = TrajectoryRequest(4, [(np.zeros(2), [1.0, 0.0, 0.0, 0.0])])
    gen.GetInputPort("goal_left").FixValue(context, bad)
    with pytest.raises(ValueError, match="goal_left request 4: waypoint 0 position"):
        Simulator(gen, context).Initialize()


def test_a_request_from_measured_starts_where_the_tool_is():
    """After hand-guiding the tool is away from the old reference: no jump back to it."""
    import numpy as np
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import Simulator

    from canopies_drake.systems.trajectory_generator import TrajectoryGenerator
    from canopies_drake.trajectory import TrajectoryRequest

    gen = TrajectoryGenerator(sides=("left",), period=0.01)
    context = gen.CreateDefaultContext()
    measured = gen.GetInputPort("X_WE_measured_left").FixValue(
        context, RigidTransform([0.5, 0.2, 1.0])
    )
    sim = Simulator(gen, context)
    sim.Initialize()
    sim.AdvanceTo(0.1)
    measured.GetMutableData().set_value(RigidTransform([0.6, 0.3, 1.1]))  # moved by hand
    goal = np.array([0.6, 0.3, 1.1])
    gen.GetInputPort("goal_left").FixValue(
        context, TrajectoryRequest(1, [(goal, np.array([1.0, 0, 0, 0]))], from_measured=True)
    )
    sim.AdvanceTo(0.2)
    pose = gen.GetOutputPort("pose_desired_left").Eval(context)
    np.testing.assert_allclose(pose[:3], goal, atol=1e-9)
