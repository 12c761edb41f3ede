"""The same controller diagram on the simulated station and, over LCM, on the simulated
station in a second process: the runs agree within the LCM path's latency."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from canopies_drake.diagram import build_harvest_diagram
from canopies_drake.scenarios import load_scenario
from tests.station.test_hardware_twin import BridgeProcess, require_real_time

SECONDS = 4.6  # detection and the pre-grasp motion of the nearest bunch, to its last 0.1 s


def scenario():
    s = load_scenario("home_pose")
    s.perception = "scripted"
    s.station.wrist_ft.force_noise_std = 0.0  # the bridge runs noise-free too
    s.station.wrist_ft.torque_noise_std = 0.0
    return s


def run(h, *, realtime):
    simulator = Simulator(h.diagram)
    if realtime:
        simulator.set_target_realtime_rate(1.0)
    simulator.Initialize()
    simulator.ResetStatistics()
    simulator.AdvanceTo(SECONDS)
    context = simulator.get_context()
    log = h.loggers["pose_measured_left"].FindLog(context)
    rate = simulator.get_actual_realtime_rate()
    return log.sample_times(), log.data()[:3].T, rate, h


@pytest.mark.slow
def test_the_controller_diagram_over_lcm_matches_the_direct_run():
    t_direct, p_direct, _, _ = run(build_harvest_diagram(scenario()), realtime=False)
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.url)
        bridge.wait_until_steady(lcm, f"{bridge.prefix}JOINT_STATE")
        h = build_harvest_diagram(
            scenario(),
            hardware=True,
            lcm=lcm,
            channel_prefix=bridge.prefix,
            wait_for_state_timeout=10.0,
        )
        t_lcm, p_lcm, rate, _ = run(h, realtime=True)
    moved = np.linalg.norm(p_direct[-1] - p_direct[0])
    assert moved > 0.05  # the tool really travelled toward the bunch
    # Same run within what the LCM round trip allows: state and command each travel one
    # publish period (10 ms) plus polling jitter, and the admittance loop closed through that
    # delay lags the direct run by up to ~0.15 s in the fastest part of the approach (tool at
    # ~0.3 m/s): 6 cm there; the runs end as the tool slows down at the pre-grasp pose, where
    # the lag costs little: within 3 cm (ending mid-motion, at 4 s, it cost up to 3.5 cm).
    p_lcm_on_direct_times = np.array([np.interp(t_direct, t_lcm, p_lcm[:, i]) for i in range(3)]).T
    error = np.linalg.norm(p_lcm_on_direct_times - p_direct, axis=1)
    if error.max() >= 0.06 or error[-1] >= 0.03:
        require_real_time(rate)  # a machine too loaded for real time measures nothing
    assert error.max() < 0.06, f"max tool position difference {error.max():.4f} m"
    assert error[-1] < 0.03, f"final tool position difference {error[-1]:.4f} m"
