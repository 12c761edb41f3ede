"""The whole diagram of Figure 2 in simulation: a bunch is harvested autonomously."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from canopies_drake.diagram import build_harvest_diagram
from canopies_drake.run_summary import bunch_in_box
from canopies_drake.scenarios import load_scenario
from canopies_drake.systems.harvest_fsm import Phase


def _harvest(until: Phase, seconds: float):
    scenario = load_scenario("home_pose")
    scenario.perception = "scripted"
    scenario.vineyard.bunches = [b for b in scenario.vineyard.bunches if b.name == "bunch_2"]
    h = build_harvest_diagram(scenario)
    simulator = Simulator(h.diagram)
    context = simulator.get_mutable_context()
    simulator.Initialize()
    fsm = h.systems["harvest_fsm"]
    fsm_context = fsm.GetMyContextFromRoot(context)
    while context.get_time() < seconds:
        simulator.AdvanceTo(context.get_time() + 0.1)
        if Phase(int(fsm.GetOutputPort("fsm_phase").Eval(fsm_context)[0])) == until:
            break
    return h, context, [(e.kind, e.phase) for e in fsm.GetOutputPort("events").Eval(fsm_context)]


def test_autonomous_grasp_and_cut_in_the_full_diagram():
    h, context, events = _harvest(Phase.PRE_RELEASE, 12.0)
    assert [p for _, p in events][:6] == [
        "detect_head",
        "pre_grasp",
        "grasp",
        "close_gripper",
        "cut",
        "pre_release",
    ]
    station = h.systems["station"]
    status = station.GetOutputPort("bunch_status").Eval(station.GetMyContextFromRoot(context))
    assert list(status) == [0.0, 1.0]  # cut from the vine, held by the left gripper
    ctrl = h.systems["hqp_controller"]
    cc = ctrl.GetMyContextFromRoot(context)
    assert ctrl.GetOutputPort("solver_status").Eval(cc)[0] < 3
    cbf = h.loggers["cbf_values"].FindLog(context).data()
    assert np.min(cbf) > -2e-3  # every safety constraint held on the way


@pytest.mark.slow
def test_full_autonomous_cycle_puts_the_bunch_in_the_box():
    h, context, events = _harvest(Phase.DONE, 30.0)
    assert ("release", "home") in events and events[-1] == ("no_bunch_left", "done")
    assert bunch_in_box(h.station, context, 0)
