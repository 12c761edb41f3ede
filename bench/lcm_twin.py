"""Benchmark: the hardware twin at real-time rate, two processes over UDP multicast loopback.

The LCM bridge (:mod:`canopies_drake.station.lcm_bridge`) runs the simulated station in a
subprocess at real-time rate; this process drives it through the hardware interface, as a
controller drives the real robot. Measured, each on a fresh bridge:

1. a constant 0.3 rad/s command on one joint for ``--seconds``: in the robot's clock, how far
   the published state strays from the station driven directly (a shift fitted once); in the
   controller's clock, the lag and the largest error of the interface's output against that
   reference, and the arrival jitter of the state messages (wall-clock arrival minus stamp);
2. the bridge killed mid-run: how long after the kill the interface's watchdog trips and the
   first zero command goes out (diagram time);
3. the harvest controller diagram over UDP against the same diagram on the simulated station
   (the first 4.6 s of ``home_pose`` with scripted perception): the largest and the final
   distance between the two tool paths.

Every figure depends on the machine's load (they are the reason these are not tests; the
tests check the same paths in lockstep on ``memq://``, tests/station/test_hardware_twin.py and
tests/integration/test_hardware_harvest.py). Judged on an idle machine: lag <= 40 ms, trip
<= timeout + 40 ms, harvest path within 6 cm (3 cm at the end). Prints the figures, whether
the bridge kept real time, then one JSON line.

    .venv/bin/python bench/lcm_twin.py [--seconds 2.0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from drake import lcmt_drake_signal  # noqa: E402
from pydrake.lcm import DrakeLcm  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402

from canopies_drake.station.hardware import Channels  # noqa: E402
from tests.integration.test_hardware_harvest import SECONDS, direct_run, scenario  # noqa: E402
from tests.station.twin import (  # noqa: E402
    JOINT_Q,
    OMEGA,
    PERIOD,
    STEP,
    TIMEOUT,
    BridgeProcess,
    Recorder,
    fit_shift,
    reference_trajectory,
    run_controller,
)


def station_over_udp(seconds: float) -> dict:
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.params)
        channels = Channels()
        steady = bridge.wait_until_steady(lcm, channels.joint_state)
        recorder = Recorder(lcm, {channels.joint_state: lcmt_drake_signal})
        run = run_controller(bridge, lcm, seconds)
    reference = reference_trajectory(seconds + 0.1)
    messages = [(w, m) for w, m in recorder.messages[channels.joint_state] if w >= run.start]
    stamps = np.array([m.timestamp * 1e-6 for _, m in messages])
    q_robot = np.array([m.val[:19] for _, m in messages])
    _, fidelity = fit_shift(
        stamps, q_robot, reference, np.arange(stamps[0] - 0.05, stamps[0] + 0.15, 0.0005)
    )
    jitter = float(np.ptp([w - m.timestamp * 1e-6 for w, m in messages]))
    n = len(run.times)
    error = np.abs(run.q - reference[1][::5][:n]).max(axis=0)
    lag, residual = fit_shift(run.times, run.q, reference, np.arange(0.0, 0.2, 0.0005), 0.05)
    rate = float(np.ptp(stamps) / np.ptp([w for w, _ in messages]))
    print(
        f"station over UDP: {seconds} s in {run.wall:.3f} s wall, bridge steady: {steady}, "
        f"bridge real-time rate {rate:.3f}\n"
        f"  robot clock: {len(messages)} state messages within {fidelity * 1e3:.3f} mrad of the "
        f"station\n  controller clock: lag {lag * 1e3:.1f} ms (message path "
        f"{(STEP + 3 * PERIOD) * 1e3:.0f} ms), max error {error[JOINT_Q] * 1e3:.2f} mrad "
        f"(moving at {OMEGA} rad/s), residual after the lag {residual * 1e3:.3f} mrad, "
        f"arrival jitter {jitter * 1e3:.1f} ms"
    )
    return {
        "bridge_steady": steady,
        "bridge_realtime_rate": round(rate, 4),
        "robot_clock_error_mrad": round(fidelity * 1e3, 4),
        "lag_ms": round(lag * 1e3, 2),
        "max_error_mrad": round(float(error[JOINT_Q]) * 1e3, 3),
        "residual_mrad": round(residual * 1e3, 4),
        "arrival_jitter_ms": round(jitter * 1e3, 2),
    }


def watchdog_after_kill() -> dict:
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.params)
        channels = Channels()
        bridge.wait_until_steady(lcm, channels.joint_state)
        command_channel = channels.command("joint_velocity_command")
        recorder = Recorder(lcm, {command_channel: lcmt_drake_signal})
        run = run_controller(bridge, lcm, 1.0, kill_at=0.5)
    after = run.times > run.kill_time
    trip = (
        run.times[after][np.argmax(run.tripped[after] > 0.5)] if run.tripped[after].any() else None
    )
    commands = [
        (m.timestamp * 1e-6, np.array(m.val)) for _, m in recorder.messages[command_channel]
    ]
    zero = next((t for t, v in commands if t > run.kill_time and not v.any()), None)
    trip_ms = None if trip is None else (trip - run.kill_time) * 1e3
    zero_ms = None if zero is None else (zero - run.kill_time) * 1e3
    print(
        f"bridge killed at {run.kill_time:.3f} s: watchdog tripped after {trip_ms} ms, first "
        f"zero command after {zero_ms} ms (timeout {TIMEOUT * 1e3:.0f} ms)"
    )
    return {"watchdog_trip_ms": trip_ms, "first_zero_command_ms": zero_ms}


def harvest_over_udp() -> dict:
    from canopies_drake.diagram import build_harvest_diagram

    t_direct, p_direct = direct_run()
    with BridgeProcess() as bridge:
        lcm = DrakeLcm(bridge.params)
        bridge.wait_until_steady(lcm, Channels().joint_state)
        h = build_harvest_diagram(
            scenario(),
            hardware=True,
            lcm=lcm,
            wait_for_state_timeout=10.0,
        )
        simulator = Simulator(h.diagram)
        simulator.set_target_realtime_rate(1.0)
        simulator.Initialize()
        simulator.ResetStatistics()
        simulator.AdvanceTo(SECONDS)
        rate = simulator.get_actual_realtime_rate()
        log = h.loggers["pose_measured_left"].FindLog(simulator.get_context())
        t_lcm, p_lcm = log.sample_times(), log.data()[:3].T
    on_direct = np.array([np.interp(t_direct, t_lcm, p_lcm[:, i]) for i in range(3)]).T
    error = np.linalg.norm(on_direct - p_direct, axis=1)
    print(
        f"harvest over UDP (real-time rate {rate:.3f}): tool path within "
        f"{error.max() * 1e3:.1f} mm of the direct run, {error[-1] * 1e3:.1f} mm at the end"
        + ("" if rate >= 0.95 else " (the controller fell behind real time: this measures load)")
    )
    return {
        "harvest_max_error_mm": round(float(error.max()) * 1e3, 2),
        "harvest_final_error_mm": round(float(error[-1]) * 1e3, 2),
        "harvest_realtime_rate": round(rate, 4),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    if not 0.5 <= args.seconds <= 30.0:  # also NaN
        parser.error(f"--seconds: expected a duration in [0.5, 30] s, got {args.seconds}")
    figures = {"load_average": round(os.getloadavg()[0], 2)}
    start = time.perf_counter()
    figures.update(station_over_udp(args.seconds))
    figures.update(watchdog_after_kill())
    figures.update(harvest_over_udp())
    figures["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
