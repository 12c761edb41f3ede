"""The same controller diagram on the simulated station and, over LCM, on the LCM bridge's
simulated station: the runs agree within the LCM path's delay.

Both sides run in one process on one ``memq://`` LCM, stepped by one simulator in simulated
time (lockstep: the bridge applies each command at its next plant step, the controller reads
each state message at its next tick), so the result does not depend on the machine's load.
The same comparison between two processes at real-time rate, over UDP, is
``bench/lcm_twin.py``'s."""

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from canopies_drake.diagram import build_harvest_diagram
from canopies_drake.robot_config import load_robot_config
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.lcm_bridge import make_lcm_bridge

SECONDS = 4.6  # detection and the pre-grasp motion of the nearest bunch, to its last 0.1 s


def scenario():
    s = load_scenario("home_pose")
    s.perception = "scripted"
    s.station.wrist_ft.force_noise_std = 0.0  # the bridge runs noise-free too
    s.station.wrist_ft.torque_noise_std = 0.0
    return s


def tool_path(h, root_context):
    log = h.loggers["pose_measured_left"].FindLog(root_context)
    return log.sample_times(), log.data()[:3].T


def direct_run():
    h = build_harvest_diagram(scenario())
    simulator = Simulator(h.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(SECONDS)
    return tool_path(h, simulator.get_context())


def lockstep_run():
    """The harvest diagram on the hardware interface and the bridge in one diagram, one memq
    LCM. The bridge publishes its state once before the controller initializes, as a running
    robot would have, so the controller starts from the robot's pose."""
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    bridge, _ = make_lcm_bridge(scenario(), load_robot_config(), lcm=lcm, publish_period=0.01)
    builder.AddNamedSystem("bridge", bridge)
    h = build_harvest_diagram(scenario(), hardware=True, lcm=lcm, wait_for_state_timeout=1.0)
    builder.AddNamedSystem("controller", h.diagram)
    simulator = Simulator(builder.Build())
    context = simulator.get_context()
    bridge.ForcedPublish(bridge.GetMyContextFromRoot(context))
    simulator.Initialize()
    simulator.AdvanceTo(SECONDS)
    interface = h.diagram.GetSubsystemByName("station")
    tripped = interface.GetOutputPort("watchdog_tripped")
    assert tripped.Eval(interface.GetMyContextFromRoot(context))[0] == 0  # the link held
    return tool_path(h, context)


def test_the_controller_diagram_over_lcm_matches_the_direct_run():
    t_direct, p_direct = direct_run()
    t_lcm, p_lcm = lockstep_run()
    moved = np.linalg.norm(p_direct[-1] - p_direct[0])
    assert moved > 0.5  # the tool really travelled toward the bunch
    # The state reaches the controller one publish period late and the command the robot one
    # plant step late; the admittance loop closed through that delay trails the direct run by
    # ~1 cm in the fastest part of the approach (measured 11 mm, 6 mm at the end). The 6 cm and
    # 3 cm of the real-time comparison over UDP were that plus wall-clock jitter.
    on_direct_times = np.array([np.interp(t_direct, t_lcm, p_lcm[:, i]) for i in range(3)]).T
    error = np.linalg.norm(on_direct_times - p_direct, axis=1)
    assert error.max() < 0.02, f"max tool position difference {error.max():.4f} m"
    assert error[-1] < 0.01, f"final tool position difference {error[-1]:.4f} m"
    assert 0.002 < error.max()  # the delay is there: the LCM path is really in the loop
