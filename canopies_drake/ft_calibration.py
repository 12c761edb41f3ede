"""Wrist F/T calibration on the simulated station: payload identification and contact
thresholds from data, as a robot commissions its sensors.

:func:`identify_payload_in_simulation` holds the arm still at a few wrist poses
(:data:`DEFAULT_WRIST_POSES`) and fits the tool's mass, centre of mass and the sensor's bias
(:func:`canopies_drake.ft_filter.identify_payload`); :func:`calibrate_contact_detector` records
a contact-free window of the filter's own output and sets the detector's thresholds from it.
Both run the station and one :class:`canopies_drake.systems.ft_filter.WristFTFilter` in a
:class:`canopies_drake.station_rig.StationRig`, so they sit above the station and the systems
(the builder's layer).
"""

from __future__ import annotations

import numpy as np

from canopies_drake.ft_filter import (
    ContactThresholds,
    FTFilterConfig,
    PayloadEstimate,
    calibrate_contact_thresholds,
    identify_payload,
)
from canopies_drake.joint_order import arm_slice
from canopies_drake.robot_config import RobotConfig
from canopies_drake.scenarios import Scenario
from canopies_drake.station_rig import StationRig
from canopies_drake.systems.ft_filter import WristFTFilter, WristKinematics

#: Wrist joint offsets (Δq5, Δq6, Δq7) [rad] from the start pose, visited in this order: from
#: home they turn gravity through all three directions of S (smallest singular value of the
#: stacked regressor ≈ 1.5), with little travel.
DEFAULT_WRIST_POSES = (
    (0.0, 0.0, 0.0),
    (0.0, 0.0, 1.2),
    (1.0, 0.0, 1.2),
    (1.0, -1.0, 0.0),
    (0.0, -1.0, -1.0),
)


def identify_payload_in_simulation(
    scenario: Scenario,
    robot: RobotConfig,
    side: str,
    poses=DEFAULT_WRIST_POSES,
    *,
    q0=None,
    speed: float = 1.8,
    settle_time: float = 0.3,
    average_time: float = 0.1,
) -> PayloadEstimate:
    """Identifies ``side``'s payload on the simulated station.

    From ``q0`` (measured layout; the scenario's home by default) the wrist joints 5–7 of that
    arm visit each offset of ``poses`` (rad) by a constant joint-velocity command (at most
    ``speed`` rad/s), then hold still for ``settle_time``; the raw wrench averaged over the next
    ``average_time`` and the orientation there are one sample of :func:`identify_payload`.
    """
    run = StationRig(scenario, robot, q0=q0, logged=("joint_position_measured", f"wrench_S_{side}"))
    kinematics = WristKinematics(robot, side)
    commanded = arm_slice(side, "commanded")
    measured = arm_slice(side, "measured")
    wrist_cmd = np.arange(commanded.start + 4, commanded.stop)
    wrist_q = np.arange(measured.start + 4, measured.stop)
    start = run.out("joint_position_measured")[wrist_q]
    rotations, wrenches = [], []
    for offset in poses:
        delta = start + np.asarray(offset, float) - run.out("joint_position_measured")[wrist_q]
        move_time = max(0.1, float(np.max(np.abs(delta))) / speed)
        command = np.zeros(18)
        command[wrist_cmd] = delta / move_time
        run.set("joint_velocity_command", command)
        run.advance(move_time)
        run.set("joint_velocity_command", np.zeros(18))
        run.advance(settle_time)
        since = run.context.get_time()
        run.advance(average_time)
        q = run.log("joint_position_measured", since).mean(axis=0)
        rotations.append(kinematics.poses(q)[0])
        wrenches.append(run.log(f"wrench_S_{side}", since).mean(axis=0))
    return identify_payload(rotations, wrenches)


def calibrate_contact_detector(
    scenario: Scenario,
    robot: RobotConfig,
    side: str,
    payload: PayloadEstimate,
    config: FTFilterConfig | None = None,
    *,
    q0=None,
    duration: float = 2.0,
    settle_time: float = 0.3,
    period: float = 0.002,
) -> ContactThresholds:
    """Detector thresholds from ``duration`` seconds of contact-free station data.

    The robot holds still at ``q0`` (the scenario's home by default) with the sensor's noise as
    the scenario configures it; the filter's own compensated, low-pass output over the window
    (after ``settle_time``) gives the per-axis statistics, so the thresholds fit the signal the
    detector tests.
    """
    config = config or FTFilterConfig()

    ft = WristFTFilter(robot, side, payload, ContactThresholds.never(), config, period)
    run = StationRig(
        scenario,
        robot,
        q0=q0,
        ft_filter=ft,
        side=side,
        logged=("wrench_S_compensated",),
        period=period,
    )
    run.advance(settle_time + duration)
    window = run.log("wrench_S_compensated", settle_time)
    return calibrate_contact_thresholds(window, config, period)
