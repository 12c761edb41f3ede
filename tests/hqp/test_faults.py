"""Faults injected into the control tick: each gives a finite command within the limits in the
same tick, the right event, no exception, and a protective stop that ends by itself."""

import numpy as np
import pytest

from canopies_drake.controller_config import FaultMonitorConfig, load_controller_config
from canopies_drake.hqp import solver as solver_module
from canopies_drake.hqp.controller import HQPController, TickStatus
from canopies_drake.hqp.faults import FaultMonitor, MonitorState, measured_rates
from canopies_drake.hqp.hierarchy import build_hierarchy, command_limits, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP
from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
from canopies_drake.kinematics import RobotKinematics, integrate_command
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions
from canopies_drake.spatial import rotation_to_quaternion

T = 0.01


@pytest.fixture(scope="module")
def setup():
    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config("figure11_admittance_posture"),
        robot,
        controller,
        kin.point_names,
        home[3:],
        base_yaw=0.0,
    )
    core = HQPController(kin, hierarchy, HierarchicalQP(18), controller.faults, T)
    _, _, v_lo, v_hi = command_limits(robot)
    return core, home, (v_lo, v_hi)


def inputs_at(core, q, push=None):
    """References holding both tools where they are; an optional push on the right tool."""
    state = core.kinematics.compute(q, np.zeros(2))
    refs = {
        s: EndEffectorReference(
            state.frames[f"{s}_tcp"].p_W.copy(),
            rotation_to_quaternion(state.frames[f"{s}_tcp"].R_W),
        )
        for s in ("left", "right")
    }
    wrench = {"left": np.zeros(6), "right": np.zeros(6) if push is None else np.asarray(push)}
    return TaskInputs(references=refs, wrench_W=wrench)


def moving(core, home):
    """A few ticks of the right tool guided by a 20 N push: the robot is moving."""
    core.reset()
    q = home.copy()
    for _ in range(20):
        result = core.tick(q, inputs_at(core, q, [0, 20, 0, 0, 0, 0]), np.zeros(2), mode=[0, 1])
        q = integrate_command(q, result.qdot, T)
    assert np.abs(result.qdot).max() > 0.05 and not result.stopped
    return q


def check_stopped(result, limits, fault):
    v_lo, v_hi = limits
    assert result.stopped and result.status is TickStatus.PROTECTIVE_STOP
    assert np.all(np.isfinite(result.qdot)) and np.array_equal(result.qdot, np.zeros(18))
    assert np.all(result.qdot >= v_lo) and np.all(result.qdot <= v_hi)
    kinds = [(e.kind, e.fault) for e in result.events]
    assert ("fault", fault) in kinds and ("protective_stop", "") in kinds


BAD_INPUTS = {
    "joint_position_measured": lambda q, i, head, mode: (
        np.where(np.arange(19) == 8, np.inf, q),
        i,
        head,
        mode,
    ),
    "head_position_measured": lambda q, i, head, mode: (q, i, np.array([np.nan, 0.0]), mode),
    "wrench_W_external_right": lambda q, i, head, mode: (
        q,
        TaskInputs(i.references, {"left": np.zeros(6), "right": np.full(6, np.nan)}),
        head,
        mode,
    ),
    "pose_desired_left": lambda q, i, head, mode: (
        q,
        TaskInputs(
            {**i.references, "left": EndEffectorReference(np.full(3, np.inf), np.r_[1.0, 0, 0, 0])},
            i.wrench_W,
        ),
        head,
        mode,
    ),
    "mode": lambda q, i, head, mode: (q, i, head, np.array([np.nan, 1.0])),
}


@pytest.mark.parametrize("port", sorted(BAD_INPUTS))
def test_a_non_finite_input_stops_at_once_and_names_the_port(setup, port):
    core, home, limits = setup
    q = moving(core, home)
    args = BAD_INPUTS[port](q, inputs_at(core, q), np.zeros(2), np.array([0.0, 1.0]))
    result = core.tick(args[0], args[1], args[2], mode=args[3])
    check_stopped(result, limits, "non_finite_input")
    assert port in next(e.detail for e in result.events if e.kind == "fault")
    # The CBF values are recomputed from the measured state when it is finite.
    finite_state = port not in ("joint_position_measured", "head_position_measured")
    assert (result.h is not None) == finite_state


@pytest.mark.parametrize("mode", [[7.0, 0.0], [0.0, 0.5], [-1.0, 1.0], [0.0, np.inf]])
def test_a_mode_that_is_neither_autonomous_nor_guided_is_a_fault(setup, mode):
    core, home, limits = setup
    q = moving(core, home)
    result = core.tick(q, inputs_at(core, q), np.zeros(2), mode=np.array(mode))
    fault = "non_finite_input" if not np.isfinite(mode).all() else "bad_mode"
    check_stopped(result, limits, fault)
    assert result.h is not None


def test_a_stale_state_stops_and_the_robot_resumes_after_the_delay(setup):
    core, home, limits = setup
    q = moving(core, home)
    result = core.tick(q, inputs_at(core, q), np.zeros(2), mode=[0, 0], stale=True)
    check_stopped(result, limits, "stale_state")
    delay = core.monitor.config.resume_delay
    ticks, events = 0, []
    while True:
        result = core.tick(q, inputs_at(core, q), np.zeros(2), mode=[0, 0])
        events += [(e.kind, e.fault) for e in result.events]
        ticks += 1
        if not result.stopped:
            break
        assert ticks < 1000
    assert events == [("fault_cleared", "stale_state"), ("resume", "")]
    # Cleared at the first good tick, resumed `delay` later, moving again at the next tick.
    assert ticks == pytest.approx(delay / T + 2, abs=1)


def test_a_solver_failure_gives_zero_and_an_event(setup, monkeypatch):
    core, home, limits = setup
    q = moving(core, home)

    class Broken:
        def solve_level(self, *args):
            return None, "injected failure"

        setups = fallbacks = rejections = 0

    monkeypatch.setattr(core.solver, "_backend", Broken())
    result = core.tick(q, inputs_at(core, q, [0, 20, 0, 0, 0, 0]), np.zeros(2), mode=[0, 1])
    check_stopped(result, limits, "solver_failure")
    assert "injected failure" in next(e.detail for e in result.events if e.kind == "fault")
    assert result.h is not None and np.all(np.isfinite(result.h[1:]))


def test_a_daqp_exception_inside_the_tick_is_a_fallback_not_a_crash(setup, monkeypatch):
    core, home, _ = setup
    q = moving(core, home)

    class Raising:
        def __init__(self, *args, **kwargs):
            raise RuntimeError("daqp exploded")

    monkeypatch.setattr(solver_module.daqp, "Model", Raising)
    result = core.tick(q, inputs_at(core, q, [0, 20, 0, 0, 0, 0]), np.zeros(2), mode=[0, 1])
    assert np.all(np.isfinite(result.qdot))  # Clarabel solved it, or the robot stopped


def test_frozen_measurements_while_moving_stop_until_the_sensor_lives(setup):
    core, home, limits = setup
    q = moving(core, home)
    frozen = q.copy()
    results = []
    for _ in range(core.monitor.config.frozen_ticks + 2):
        result = core.tick(
            frozen, inputs_at(core, q, [0, 20, 0, 0, 0, 0]), np.zeros(2), mode=[0, 1]
        )
        results.append(result)
    onset = next(k for k, r in enumerate(results) if r.stopped)
    assert onset == core.monitor.config.frozen_ticks  # the k-th repeated sample
    check_stopped(results[onset], limits, "frozen_measurements")
    # Stopped, the frozen sensor stays a fault (the robot is told to hold, nothing proves the
    # link is alive); a changed measurement clears it.
    for _ in range(100):
        assert core.tick(frozen, inputs_at(core, q), np.zeros(2), mode=[0, 0]).stopped
    q_alive = frozen + 1e-6
    result = core.tick(q_alive, inputs_at(core, q_alive), np.zeros(2), mode=[0, 0])
    assert ("fault_cleared", "frozen_measurements") in [(e.kind, e.fault) for e in result.events]


def monitor_run(commanded, measured):
    """Drives the monitor with a command and the measured motion it produced (per tick, 18)."""
    monitor, state = FaultMonitor(FaultMonitorConfig(), T), MonitorState()
    q = np.zeros(19)
    found = []
    for k, (u, dq) in enumerate(zip(commanded, measured, strict=True)):
        q = q.copy()
        q[0] += dq[0] * T
        q[2:] += dq[1:] * T
        faults, fields = monitor.motion_faults(state, q, u)
        state, events, stopped = monitor.update(state, k * T, faults, 0.0, **fields)
        found += [(k, e.kind, e.fault) for e in events]
    return found


def test_a_joint_driven_past_its_command_is_overpowered_and_one_held_back_is_blocked():
    n = 100
    command = np.zeros((n, 18))
    command[:, 8] = 0.3
    # Tracking with a one-tick lag and 5 % error: nothing.
    follow = np.roll(command, 1, axis=0) * 1.05
    assert monitor_run(command, follow) == []
    # Driven 0.3 rad/s faster than commanded: overpowered once the leaky integral of the
    # excess (time constant 0.2 s) passes 0.05 rad, after 0.36 s; 1 rad/s faster, after 0.05 s.
    found = monitor_run(command, command * 2.0)
    assert found[0][1:] == ("fault", "overpowered") and 30 <= found[0][0] <= 40
    found = monitor_run(command, command + 1.0)
    assert found[0][1:] == ("fault", "overpowered") and found[0][0] <= 6
    # Driven the other way: overpowered too.
    found = monitor_run(command, -command)
    assert found[0][1:] == ("fault", "overpowered")
    # Held still while the other joints' readings live (noise): blocked. With every reading
    # repeated it would be frozen measurements.
    held = np.zeros((n, 18))
    held[:, 9] = 1e-3 * np.sin(np.arange(n))
    found = monitor_run(command, held)
    assert found[0][1:] == ("fault", "blocked") and found[0][0] < 50


def test_measured_rates_map_the_base_onto_its_heading():
    q0, q1 = np.zeros(19), np.zeros(19)
    q0[2] = q1[2] = np.pi / 2
    q1[1] = 0.01  # 1 cm along +y: forward for a base facing +y
    q1[10] = 0.02
    rates = measured_rates(q0, q1, T)
    assert rates[0] == pytest.approx(1.0) and rates[9] == pytest.approx(2.0)


def test_a_stop_on_a_guided_tool_holds_until_the_person_lets_go():
    monitor, state = FaultMonitor(FaultMonitorConfig(), T), MonitorState()
    state, events, stopped = monitor.update(state, 0.0, {"overpowered": "x"}, 60.0)
    assert stopped
    t = T
    while t < 2.0:  # the fault is gone, but the person still pushes 60 N
        state, events, stopped = monitor.update(state, t, {}, 60.0)
        assert stopped
        t += T
    state, events, stopped = monitor.update(state, t, {}, 2.0)
    assert not stopped and [e.kind for e in events] == ["resume"]
