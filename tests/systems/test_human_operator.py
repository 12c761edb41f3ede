"""The simulated operator: guidance after a help request, scripted pushes, and its push felt at
the simulated station's wrist."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.common.yaml import yaml_load_typed
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from canopies_drake.experiment_config import OperatorConfig, Push
from canopies_drake.scenarios import load_scenario, resolve
from canopies_drake.station.sim_station import make_simulated_station
from canopies_drake.systems.human_operator import (
    GUIDING,
    IDLE,
    RELEASED,
    WAITING,
    HumanOperator,
    lab_push_sequence,
)

PERIOD = 0.01
TARGET = np.array([0.55, -0.35, 1.25])
G = 9.81


class Rig:
    """The operator alone in a Simulator; ``step`` sets the inputs for tick t_k and advances to
    t_k + PERIOD / 2, so the outputs read then are the ones computed at t_k from those inputs."""

    def __init__(self, operator, connect_tcp=True):
        self.operator = operator
        self.simulator = Simulator(operator)
        self.context = self.simulator.get_mutable_context()
        self.help = operator.GetInputPort("help_request").FixValue(self.context, np.zeros(2))
        self.tcp = None
        if connect_tcp:
            operator.GetInputPort("target_W_right").FixValue(self.context, TARGET)
            self.tcp = operator.GetInputPort("X_WE_measured_right").FixValue(
                self.context, RigidTransform()
            )
        self.simulator.Initialize()

    def run(self, t_end, p_of_t=None, request_of_t=lambda t: (0.0, 0.0)):
        """Arrays t, p (right TCP), wrench_left, wrench_right, state over ticks in [0, t_end)."""
        rows = {k: [] for k in ("t", "p", "wrench_left", "wrench_right", "state")}
        for k in range(int(round(t_end / PERIOD))):
            t = k * PERIOD
            self.help.GetMutableData().set_value(np.asarray(request_of_t(t), float))
            if self.tcp is not None:
                p = np.asarray(p_of_t(t), float)
                self.tcp.GetMutableData().set_value(RigidTransform(p))
                rows["p"].append(p)
            self.simulator.AdvanceTo(t + PERIOD / 2)
            rows["t"].append(t)
            for name in ("wrench_left", "wrench_right"):
                port = self.operator.GetOutputPort(name.replace("wrench", "wrench_external_W"))
                rows[name].append(port.Eval(self.context).copy())
            rows["state"].append(self.operator.GetOutputPort("operator_state").Eval(self.context))
        return {k: np.array(v) for k, v in rows.items()}


def backward_velocity(p):
    v = np.zeros_like(p)
    v[1:] = np.diff(p, axis=0) / PERIOD
    return v


def test_guidance_waits_pulls_toward_the_target_bounded_and_releases_when_aligned_and_slow():
    cfg = OperatorConfig()  # defaults: 2 s delay, 60 N/m, 20 N·s/m, 15 N, 1.5 cm, 2 cm/s, 0.3 s
    t_request, t_move, tau = 0.5, 2.7, 0.5
    p0 = TARGET + np.array([-0.3, 0.2, -0.2])
    t_jump, t_drop, t_again = 5.5, 6.0, 6.5

    def p_of_t(t):
        # A compliant arm following the hand: still until t_move, then an exponential approach;
        # at t_jump (after the release) something knocks it 10 cm off the target.
        if t < t_move:
            return p0
        p = TARGET + (p0 - TARGET) * np.exp(-(t - t_move) / tau)
        return p + ([0.0, 0.0, 0.1] if t >= t_jump else 0.0)

    def request_of_t(t):
        requested = t_request <= t < t_drop or t >= t_again
        return (1.0, 1.0) if requested else (0.0, 0.0)

    out = Rig(HumanOperator(cfg, period=PERIOD)).run(9.0, p_of_t, request_of_t)
    t, p, f = out["t"], out["p"], out["wrench_right"][:, :3]
    phase = out["state"][:, 0]
    assert not np.any(out["wrench_left"])
    assert not np.any(out["wrench_right"][:, 3:])  # no torque

    # Nothing before the request, waiting through the reaction delay, then grabbing.
    t_grab = t_request + cfg.reaction_delay
    assert np.all(phase[t < t_request - 1e-9] == IDLE)
    waiting = (t > t_request - 1e-9) & (t < t_grab - 1e-9)
    assert np.all(phase[waiting] == WAITING) and np.all(out["state"][waiting, 1] == 1)
    assert not np.any(f[t < t_grab - 1e-9])
    first = np.flatnonzero(np.linalg.norm(f, axis=1) > 0)[0]
    assert t[first] == pytest.approx(t_grab)

    # Guiding: the bounded spring–damper toward the target, with the backward-difference speed.
    guiding = phase == GUIDING
    e = TARGET - p
    expected = cfg.stiffness * e - cfg.damping * backward_velocity(p)
    norms = np.linalg.norm(expected, axis=1, keepdims=True)
    expected *= np.minimum(1.0, cfg.max_force / norms)
    np.testing.assert_allclose(f[guiding], expected[guiding], atol=1e-9)
    force = np.linalg.norm(f, axis=1)
    assert force.max() <= cfg.max_force + 1e-9
    assert np.sum(np.isclose(force, cfg.max_force)) >= 10  # saturated while far
    cosine = np.sum(f * e, axis=1) / (force * np.linalg.norm(e, axis=1) + 1e-300)
    assert np.all(cosine[guiding] > 0.999)  # from the TCP toward the target

    # Release once aligned (< 1.5 cm) and slow (< 2 cm/s) for 0.3 s, not a tick earlier.
    speed = np.linalg.norm(backward_velocity(p), axis=1)
    aligned = (np.linalg.norm(e, axis=1) < cfg.tolerance) & (speed < cfg.release_speed)
    k_release = np.flatnonzero(phase == RELEASED)[0]
    k_aligned = np.flatnonzero(aligned[:k_release] == 0)[-1] + 1  # start of the aligned run
    assert t[k_release] - t[k_aligned] == pytest.approx(cfg.release_hold)
    assert not np.any(f[k_release:][t[k_release:] < t_again + cfg.reaction_delay - 1e-9])
    # Knocked away after the release: the operator does not grab again on the same request.
    after_jump = (t >= t_jump) & (t < t_drop - 1e-9)
    assert np.all(phase[after_jump] == RELEASED)
    # A new request (rising edge) after the drop: waits again, then pulls the tool back.
    assert np.all(phase[(t >= t_drop) & (t < t_again - 1e-9)] == IDLE)
    regrab = np.flatnonzero(phase == GUIDING)
    assert t[regrab[regrab > k_release][0]] == pytest.approx(t_again + cfg.reaction_delay)
    assert f[-1, 2] < -5.0  # 10 cm above the target: pulled down


def test_a_fast_pass_through_the_target_is_not_a_release_and_damping_resists_motion():
    cfg = OperatorConfig(reaction_delay=0.2)
    speed = 0.1  # m/s along x, through the target at t = 1 s

    def p_of_t(t):
        return TARGET + [speed * (t - 1.0), 0.0, 0.0]

    out = Rig(HumanOperator(cfg, period=PERIOD)).run(2.0, p_of_t, lambda t: (1.0, 1.0))
    phase, f = out["state"][:, 0], out["wrench_right"][:, :3]
    assert not np.any(phase == RELEASED)
    at_target = np.argmin(np.abs(out["t"] - 1.0))
    np.testing.assert_allclose(f[at_target], [-cfg.damping * speed, 0.0, 0.0], atol=1e-9)


def test_scripted_pushes_appear_in_their_windows_only_regardless_of_help_requests():
    pushes = [
        Push(1.0, 1.5, "right", [0.0, 5.0, 0.0]),
        Push(1.2, 1.3, "right", [1.0, 0.0, 0.0], [0.0, 0.0, 0.2]),  # overlaps: they add
        Push(0.3, 0.6, "left", [0.0, 0.0, -3.0]),
    ]
    # A help request stays pending (long delay) and no pose is connected: pushes still apply.
    operator = HumanOperator(OperatorConfig(reaction_delay=10.0), pushes, period=PERIOD)
    out = Rig(operator, connect_tcp=False).run(2.0, request_of_t=lambda t: (1.0, 0.0))
    t = out["t"]
    for side in ("left", "right"):
        expected = np.zeros((len(t), 6))
        for push in pushes:
            if push.side == side:
                inside = (t > push.t_start - 1e-9) & (t < push.t_end - 1e-9)
                expected[inside] += push.wrench()
        np.testing.assert_allclose(out[f"wrench_{side}"], expected, atol=1e-12)
    assert np.all(out["state"][:, 0] == WAITING)
    right = out["wrench_right"]
    assert np.count_nonzero(right[:, 1]) == 50 and np.count_nonzero(right[:, 5]) == 10


def test_a_pull_toward_a_point_has_its_velocity_estimate_from_its_first_tick():
    """The TCP is sampled from one update before a ``toward_W`` push: its very first tick
    already damps with the backward-difference speed; after the push, a help request's first
    sample has none (the samples paused in between)."""
    cfg = OperatorConfig(reaction_delay=0.0)
    push = Push(1.0, 1.2, "right", toward_W=list(TARGET))
    velocity = np.array([0.0, 0.2, 0.0])

    def p_of_t(t):
        return TARGET + [-0.05, 0.0, 0.0] + velocity * (t - 1.1)

    out = Rig(HumanOperator(cfg, [push], period=PERIOD)).run(
        2.0, p_of_t, lambda t: (1.0, 1.0) if t >= 1.5 - 1e-9 else (0.0, 0.0)
    )
    t, p, f = out["t"], out["p"], out["wrench_right"][:, :3]
    inside = (t > push.t_start - 1e-9) & (t < push.t_end - 1e-9)
    expected = cfg.stiffness * (TARGET - p) - cfg.damping * velocity
    np.testing.assert_allclose(f[inside], expected[inside], atol=1e-9)
    assert not np.any(f[(t < push.t_start - 1e-9) | ((t > push.t_end - 1e-9) & (t < 1.5 - 1e-9))])
    k = np.flatnonzero(t > 1.5 - 1e-9)
    np.testing.assert_allclose(f[k[0]], cfg.stiffness * (TARGET - p[k[0]]), atol=1e-9)
    np.testing.assert_allclose(f[k[1]], expected[k[1]], atol=1e-9)


def test_lab_push_sequence_is_the_papers_three_pushes():
    directions = {"other_arm": [0.0, 0.4, 0.0], "torso": [-2.0, 2.0, 0.0], "base": [0, 0, -1]}
    pushes = lab_push_sequence("right", directions, magnitude=10.0, duration=5.0, gap=8.0)
    assert [(p.t_start, p.t_end) for p in pushes] == [(20.0, 25.0), (33.0, 38.0), (46.0, 51.0)]
    assert all(p.side == "right" and not np.any(p.torque_W) for p in pushes)
    for push, d in zip(pushes, directions.values(), strict=True):
        np.testing.assert_allclose(push.force_W, 10.0 * np.asarray(d) / np.linalg.norm(d))
    with pytest.raises(ValueError, match="torso"):
        lab_push_sequence("right", {"torso": [0.0, 0.0, 0.0]})


def test_config_and_pushes_load_from_yaml_and_are_validated():
    cfg = yaml_load_typed(
        schema=OperatorConfig,
        data="reaction_delay: 1.5\nmax_force: 12\n",
        defaults=OperatorConfig(),
    )
    assert (cfg.reaction_delay, cfg.max_force, cfg.stiffness) == (1.5, 12.0, 60.0)
    push = yaml_load_typed(
        schema=Push, data="{t_start: 1, t_end: 2, side: left, force_W: [1, 2, 3]}"
    )
    assert push.side == "left" and push.force_W == [1.0, 2.0, 3.0] and push.torque_W == [0, 0, 0]
    with pytest.raises(ValueError, match="max_force"):
        HumanOperator(OperatorConfig(max_force=0.0))
    with pytest.raises(ValueError, match="side"):
        HumanOperator(pushes=[Push(0.0, 1.0, "middle", [1.0, 0.0, 0.0])])


class TcpPose(LeafSystem):
    """X_WT of ``{side}_tcp`` from the plant's body poses and the frame's fixed offset."""

    def __init__(self, plant, robot_instance, side):
        super().__init__()
        frame = plant.GetFrameByName(f"{side}_tcp", robot_instance)
        self._body, self._X_BT = frame.body().index(), frame.GetFixedPoseInBodyFrame()
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self.DeclareAbstractOutputPort(
            "X_WE",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda c, out: out.set_value(self._poses.Eval(c)[self._body] @ self._X_BT),
        )


def test_closed_loop_the_wrist_feels_the_operators_force():
    scenario = load_scenario("home_pose")
    scenario.station.wrist_ft.force_noise_std = 0.0
    scenario.station.wrist_ft.torque_noise_std = 0.0
    scenario.vineyard.bunches = []
    robot, _ = resolve(scenario)
    builder = DiagramBuilder()
    station = make_simulated_station(scenario, robot)
    builder.AddSystem(station.diagram)
    cfg = OperatorConfig(reaction_delay=0.6)  # the station settles from its start for ~0.3 s
    operator = builder.AddSystem(HumanOperator(cfg, period=PERIOD))
    tcp = builder.AddSystem(TcpPose(station.plant, station.robot, "right"))
    builder.Connect(station.diagram.GetOutputPort("body_poses"), tcp.get_input_port())
    builder.Connect(tcp.get_output_port(), operator.GetInputPort("X_WE_measured_right"))
    for side in ("left", "right"):
        name = f"wrench_external_W_{side}"
        builder.Connect(operator.GetOutputPort(name), station.diagram.GetInputPort(name))
    held = {"joint_velocity_command": 18, "head_position_command": 2}
    held |= {"tool_command_left": 2, "tool_command_right": 2}
    for name, size in held.items():  # zero velocity: the stiff servos hold the arm
        source = builder.AddSystem(ConstantVectorSource(np.zeros(size)))
        builder.Connect(source.get_output_port(), station.diagram.GetInputPort(name))
    help_source = builder.AddSystem(ConstantVectorSource([1.0, 1.0]))
    builder.Connect(help_source.get_output_port(), operator.GetInputPort("help_request"))
    diagram = builder.Build()

    context = diagram.CreateDefaultContext()
    X_WT0 = tcp.get_output_port().Eval(tcp.GetMyContextFromRoot(context))
    target = X_WT0.translation() + [0.05, -0.10, 0.08]
    operator.GetInputPort("target_W_right").FixValue(
        operator.GetMyMutableContextFromRoot(context), target
    )
    simulator = Simulator(diagram, context)
    simulator.Initialize()
    plant_context = station.plant.GetMyContextFromRoot(context)
    station_context = station.diagram.GetMyContextFromRoot(context)
    S = station.plant.GetFrameByName("right_tool_link", station.robot)

    def wrench_W():
        """The raw wrist force re-expressed in W."""
        R_WS = S.CalcPoseInWorld(plant_context).rotation()
        return R_WS @ station.diagram.GetOutputPort("wrench_S_right").Eval(station_context)[:3]

    def push():
        port = operator.GetOutputPort("wrench_external_W_right")
        return port.Eval(operator.GetMyContextFromRoot(context))[:3]

    simulator.AdvanceTo(0.55)
    assert not np.any(push())
    before = wrench_W()
    np.testing.assert_allclose(before, [0.0, 0.0, -0.65 * G], atol=0.05)
    simulator.AdvanceTo(1.2)
    f = push()
    assert np.linalg.norm(f) == pytest.approx(
        cfg.stiffness * np.linalg.norm(target - X_WT0.translation()), rel=0.05
    )
    felt = wrench_W() - before
    angle = np.degrees(np.arccos(felt @ f / (np.linalg.norm(felt) * np.linalg.norm(f))))
    assert angle < 3.0, (felt, f)
    state = operator.GetOutputPort("operator_state").Eval(operator.GetMyContextFromRoot(context))
    assert list(state[:2]) == [GUIDING, 1]
    assert np.linalg.norm(felt) == pytest.approx(np.linalg.norm(f), rel=0.05)
    X_WT = tcp.get_output_port().Eval(tcp.GetMyContextFromRoot(context))
    assert np.linalg.norm(X_WT.translation() - X_WT0.translation()) < 0.01
