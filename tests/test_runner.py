"""Runner pieces that need no simulation: the harvest verdict's help sequence (each help
request, then its guided phase, then a cut) and the frozen heap around a simulation."""

import gc

import numpy as np
import pytest

from canopies_drake.joint_order import COMMANDED_VELOCITIES, MEASURED_JOINTS
from canopies_drake.robot_config import load_robot_config
from canopies_drake.run_summary import harvest_verdict, help_sequence_ok, motion_figures
from canopies_drake.runner import frozen_heap


def test_help_is_followed_by_the_guided_phase_before_the_cut():
    assert help_sequence_ok(["transition", "help_request", "guided_end", "grasp", "cut", "release"])
    # A bunch harvested on its own before the one that needed help does not count against it.
    autonomous_first = ["grasp", "cut", "release", "help_request", "guided_end", "cut", "release"]
    assert help_sequence_ok(autonomous_first)
    # Two bunches that needed help, each guided in turn.
    assert help_sequence_ok(["help_request", "guided_end", "cut", "release"] * 2)


def test_a_cut_before_the_guided_phase_ends_fails():
    assert not help_sequence_ok(["help_request", "cut", "guided_end", "release"])
    assert not help_sequence_ok(["help_request", "guided_end", "cut", "help_request", "release"])
    assert not help_sequence_ok(["help_request"])  # never guided to the end
    assert not help_sequence_ok(["cut", "release"])  # no help asked: nothing to check


def test_help_asked_again_or_given_up_is_a_valid_sequence():
    again = ["help_request", "guided_timeout", "help_request", "guided_end", "cut", "release"]
    assert help_sequence_ok(again)
    given_up = ["help_request", "guided_timeout", "help_request", "guided_timeout"]
    assert help_sequence_ok(given_up + ["help_request", "guided_end", "cut", "release"])
    assert not help_sequence_ok(["help_request", "help_request", "cut", "guided_end"])


def test_the_heap_is_frozen_only_while_simulating():
    assert gc.get_freeze_count() == 0
    with frozen_heap():
        assert gc.get_freeze_count() > 0  # the objects alive before the block
        assert gc.isenabled()  # new objects are still collected
    assert gc.get_freeze_count() == 0
    with pytest.raises(KeyboardInterrupt), frozen_heap():
        raise KeyboardInterrupt  # Ctrl-C in a run: the heap is unfrozen all the same
    assert gc.get_freeze_count() == 0


def test_fault_figures_count_onsets_and_the_time_stopped():
    from canopies_drake.run_summary import fault_figures

    events = [
        {"time": 1.0, "kind": "fault", "fault": "overpowered"},
        {"time": 1.0, "kind": "protective_stop"},
        {"time": 1.2, "kind": "fault", "fault": "overspeed"},
        {"time": 1.5, "kind": "fault_cleared", "fault": "overpowered"},
        {"time": 2.5, "kind": "resume"},
        {"time": 4.0, "kind": "fault", "fault": "solver_failure"},
        {"time": 4.0, "kind": "protective_stop"},
    ]
    figures = fault_figures(events, t_end=5.0)
    assert figures["fault_counts"]["overpowered"] == 1
    assert figures["fault_counts"]["overspeed"] == 1
    assert figures["fault_counts"]["solver_failure"] == 1
    assert figures["fault_counts"]["frozen_measurements"] == 0
    assert figures["protective_stops"] == 2
    assert figures["protective_stop_s"] == 1.5 + 1.0  # the last stop runs to the end
    assert figures["stopped_at_end"]


@pytest.mark.parametrize(
    "where, upside_down, inside",
    [
        ((0.05, -0.1, 0.25), False, True),  # hanging upright over the floor
        ((-0.12, 0.166, -0.06), True, True),  # tipped over: the stem through the floor
        ((0.0, 0.0, 0.60), False, False),  # still above the rim
        ((0.0, 0.40, 0.25), False, False),  # beside the box
    ],
)
def test_a_bunch_counts_in_the_box_by_its_centre_of_mass(where, upside_down, inside):
    """Seen in the field campaign: a bunch dropped in the box tipped over and came to rest
    upside down with its peduncle frame 6 cm under the floor (the stem has no collision
    geometry); the verdict counted it out."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from canopies_drake.robot_config import load_robot_config
    from canopies_drake.run_summary import bunch_in_box
    from canopies_drake.scenarios import load_scenario
    from canopies_drake.station.sim_station import make_simulated_station
    from canopies_drake.station_config import BunchConfig

    scenario = load_scenario("home_pose")
    scenario.vineyard.bunches = [BunchConfig("b", [0.2, 0.78, 1.6], mass=0.4)]
    station = make_simulated_station(scenario, load_robot_config())
    context = station.diagram.CreateDefaultContext()
    plant = station.plant
    pc = plant.GetMyMutableContextFromRoot(context)
    X_WB = plant.GetFrameByName("collecting_box").CalcPoseInWorld(pc)
    turn = RollPitchYaw(np.pi if upside_down else 0.0, 0.0, 0.0)
    body = plant.GetBodyByName("peduncle", station.bunches[0].model_instance)
    plant.SetFreeBodyPose(pc, body, X_WB @ RigidTransform(turn, where))
    assert bunch_in_box(station, context, 0) == inside


def test_motion_figures_name_the_fastest_joint_by_its_own_limit():
    """The wrist at 2.1 rad/s (1.077 of its 1.95) beats the torso yaw at 0.72 (1.029 of its
    0.7), although the wrist is not the largest speed of all (the base's 3 m/s is not judged)."""
    n = 50
    arrays = {
        "t": np.arange(n) * 0.01,
        "joint_velocity_measured": np.zeros((n, len(MEASURED_JOINTS))),
        "joint_velocity_command": np.zeros((n, len(COMMANDED_VELOCITIES))),
    }
    v = arrays["joint_velocity_measured"]
    v[10, MEASURED_JOINTS.index("base_x")] = 3.0
    v[20, MEASURED_JOINTS.index("torso_yaw")] = 0.72
    v[30, MEASURED_JOINTS.index("right_arm_7")] = -2.1
    figures = motion_figures(load_robot_config(), arrays)
    assert figures["largest_velocity_ratio"] == pytest.approx(2.1 / 1.95)
    assert figures["largest_velocity_joint"] == "right_arm_7"


def _events(*kinds, last_phase="done"):
    events = [{"kind": k, "phase": "carry", "time": float(i)} for i, k in enumerate(kinds)]
    return events + [{"kind": "transition", "phase": last_phase, "time": 99.0}]


def test_a_simulated_harvest_passes_only_with_every_bunch_in_the_box():
    events = _events("grasp", "cut", "release", "grasp", "cut", "release")
    verdict = harvest_verdict([True, True], events, safety=True)
    assert verdict == {
        "bunches_in_box": 2,
        "all_bunches_in_box": True,
        "safety_respected": True,
        "finished": True,
        "pass": True,
    }
    assert not harvest_verdict([True, False], events, safety=True)["pass"]
    assert not harvest_verdict([True, True], events, safety=False)["pass"]
    assert not harvest_verdict([True], _events("release", last_phase="carry"), True)["pass"]


def test_on_hardware_the_box_is_unknown_and_the_releases_are_counted():
    """The controller side does not see into the box: the verdict counts the releases and
    leaves the box out of ``pass``, which still needs safety and a finished FSM."""
    events = _events("grasp", "cut", "release", "grasp", "release")
    verdict = harvest_verdict(None, events, safety=True)
    assert verdict["bunches_in_box"] is None and verdict["all_bunches_in_box"] is None
    assert verdict["bunches_released"] == 2 and verdict["pass"] is True
    assert not harvest_verdict(None, events, safety=False)["pass"]
    assert not harvest_verdict(None, _events("release", last_phase="carry"), True)["pass"]
