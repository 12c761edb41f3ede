"""Pushes on a hand-guided tool in full dynamics (the lab hand-guiding diagram, Figure 8): up to
what a person guiding a tool pushes (50 N), the safety distances hold to 1 mm; a push the servos
cannot resist is detected as overpowering, with a protective stop, never hidden. Every distance
is recomputed from Drake's frame poses (canopies_drake.safety_audit), not from the controller."""

import numpy as np
import pytest

from canopies_drake.run_summary import CBF_TOLERANCE
from canopies_drake.runner import simulate
from canopies_drake.safety_audit import SafetyAudit
from canopies_drake.scenarios import load_scenario, resolve
from canopies_drake.systems.human_operator import Push

DOWN, TORSO, SIDEWAYS = [0.0, 0.0, -1.0], [-0.55, 0.55, 0.25], [0.3, -1.0, 0.3]


def push_run(force: float, direction, seconds: float = 2.5):
    scenario = load_scenario("hand_guiding_validation")
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    scenario.lab.pushes = [Push(0.5, 0.5 + seconds, "right", list(force * d))]
    scenario.duration = 2.5 + seconds  # 2 s after the release: a stop has ended by then
    run = simulate(scenario)
    robot, controller = resolve(scenario)
    audit = SafetyAudit(robot, controller)
    worst = min(audit(q).worst for q in run.arrays["joint_position_measured"])
    kinds = [(e["kind"], e.get("fault", "")) for e in run.events if e.get("source")]
    return run, worst, kinds


@pytest.mark.slow
@pytest.mark.parametrize("direction", [DOWN, TORSO])
def test_a_50_N_push_into_a_constraint_breaches_it_by_less_than_1_mm(direction):
    run, worst, kinds = push_run(50.0, direction)
    assert worst > -CBF_TOLERANCE
    assert kinds == []  # no fault, no stop: the servos resisted
    assert run.summary["verdict"]["safety_respected"]


@pytest.mark.slow
@pytest.mark.parametrize("force", [65.0, 80.0])
def test_a_push_the_servos_cannot_resist_is_reported_as_overpowering_with_a_stop(force):
    """Straight down at the base wall: the wrist gives way (its 20 N·m), the tool goes through
    the wall; the monitor sees the joints move against the command within ~0.2 s."""
    run, worst, kinds = push_run(force, DOWN)
    assert worst < -CBF_TOLERANCE  # physically breached: the plant yields
    assert ("fault", "overpowered") in kinds and ("protective_stop", "") in kinds
    onset = next(e["time"] for e in run.events if e.get("fault") == "overpowered")
    assert onset < 0.5 + 0.3
    assert run.summary["fault_counts"]["overpowered"] >= 1
    assert not run.summary["verdict"]["pass"]
    # After the person lets go the stop ends by itself.
    assert kinds[-1] == ("resume", "")


@pytest.mark.slow
def test_an_80_N_push_in_free_space_commands_at_most_the_cap_and_overspeed_stops_it():
    """The commanded tool speed J q̇ never exceeds 0.25 m/s; the 80 N step drives the tool
    past the servos' resistance for a moment (~0.28 m/s), which the monitor stops."""
    from canopies_drake.kinematics import RobotKinematics

    run, worst, kinds = push_run(80.0, SIDEWAYS, seconds=1.0)
    robot, controller = resolve(load_scenario("hand_guiding_validation"))
    kin = RobotKinematics(robot)
    q, u = run.arrays["joint_position_measured"], run.arrays["joint_velocity_command"]
    commanded = [
        np.linalg.norm(kin.compute(qk).frames["right_tcp"].J_W[:3] @ uk)
        for qk, uk in zip(q, u, strict=True)
    ]
    assert max(commanded) <= controller.guided_max_tool_speed * 1.01
    assert ("fault", "overspeed") in kinds and ("protective_stop", "") in kinds
    assert worst > -CBF_TOLERANCE
