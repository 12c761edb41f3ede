"""Benchmark: one control tick of the paper's full hierarchy on the project's robot.

Hierarchy: Figure 11 (joint limits | self-collisions + virtual wall | admittance of both end
effectors | preferred posture), i.e. >= 86 safety rows above 12 admittance and 16 posture rows.
Both tool references move on circles while a kinematic rollout integrates the commands, so the
active sets change from tick to tick. Prints the median and p99 of (a) the cascade alone and
(b) the whole tick (kinematics + task rows + cascade), the same-run ratio against Drake's
``DoDifferentialInverseKinematics`` (one constrained QP on the same 12 end-effector rows and
joint limits; pydrake does not bind its AddLinearVelocityConstraint, so DiffIK carries none of
the 71 CBF rows and does strictly less work) and a scaling table, then one JSON line.

    .venv/bin/python bench/hqp_tick.py [--ticks 3000]

Targets on one core here: tick median <= 500 µs, p99 <= 1500 µs.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DoDifferentialInverseKinematics,
)

from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.hierarchy import build_hierarchy, command_limits, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP
from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
from canopies_drake.kinematics import RobotKinematics, integrate_command
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions
from canopies_drake.spatial import rotation_to_quaternion


def circle_references(start, t):
    """Tool references on 6 cm circles at 0.25 Hz about their start poses."""
    w = 2 * np.pi * 0.25
    refs = {}
    for k, (side, (p0, quat)) in enumerate(start.items()):
        phase = w * t + k * np.pi / 2
        offset = 0.06 * np.array([0.0, np.cos(phase) - 1, np.sin(phase)])
        velocity = 0.06 * w * np.array([0.0, -np.sin(phase), np.cos(phase)])
        accel = -0.06 * w * w * np.array([0.0, np.cos(phase), np.sin(phase)])
        refs[side] = EndEffectorReference(
            p0 + offset, quat, np.r_[velocity, np.zeros(3)], np.r_[accel, np.zeros(3)]
        )
    return refs


def percentiles(samples_s):
    us = np.asarray(samples_s) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=3000)
    args = parser.parse_args()

    robot, controller = load_robot_config(), load_controller_config()
    kin = RobotKinematics(robot)
    home = home_positions(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config("figure11_admittance_posture"),
        robot,
        controller,
        kin.point_names,
        home[3:],
    )
    core = HQPController(kin, hierarchy, HierarchicalQP(18))
    s0 = kin.compute(home)
    start = {
        s: (s0.frames[f"{s}_tcp"].p_W.copy(), rotation_to_quaternion(s0.frames[f"{s}_tcp"].R_W))
        for s in ("left", "right")
    }
    T = controller.period

    q = home.copy()
    cascade, tick, states = [], [], []
    for k in range(args.ticks + 200):
        refs = circle_references(start, k * T)
        result = core.tick(q, TaskInputs(references=refs))
        if k >= 200:  # warm-up: imports, JIT compilation, first factorizations
            cascade.append(result.times_s["cascade"])
            tick.append(result.times_s["total"])
            states.append((q, refs))  # only what DiffIK needs: no state kept alive
        q = integrate_command(q, result.qdot, T)
    rows = {
        name: r.A.shape[0]
        for name, r in zip(
            hierarchy.names,
            hierarchy.levels(result.state, TaskInputs(references=refs)),
            strict=True,
        )
    }

    # Drake's DiffIK on the same states: the 12 end-effector rows as one constrained QP.
    q_lo, q_hi, v_lo, v_hi = command_limits(robot)
    params = DifferentialInverseKinematicsParameters(18, 18)
    params.set_time_step(T)
    params.set_joint_position_limits(
        (np.where(np.isfinite(q_lo), q_lo, -1e6), np.where(np.isfinite(q_hi), q_hi, 1e6))
    )
    params.set_joint_velocity_limits((v_lo, v_hi))
    params.set_nominal_joint_position(np.r_[0.0, home[2:]])
    diffik, diffik_tick = [], []
    for q_k, refs in states:
        t0 = time.perf_counter()
        state = kin.compute(q_k)
        J = np.vstack([state.frames[f"{s}_tcp"].J_W for s in ("left", "right")])
        V = np.concatenate(
            [
                refs[s].velocity
                + np.r_[5.0 * (refs[s].p - state.frames[f"{s}_tcp"].p_W), np.zeros(3)]
                for s in ("left", "right")
            ]
        )
        t1 = time.perf_counter()
        DoDifferentialInverseKinematics(np.r_[0.0, q_k[2:]], np.zeros(18), V, J, params)
        t2 = time.perf_counter()
        diffik.append(t2 - t1)
        diffik_tick.append(t2 - t0)

    c_med, c_p99 = percentiles(cascade)
    t_med, t_p99 = percentiles(tick)
    d_med, d_p99 = percentiles(diffik)
    dt_med, _ = percentiles(diffik_tick)
    print(f"hierarchy: {' | '.join(f'{n} ({m} rows)' for n, m in rows.items())}")
    print(f"ticks measured: {len(tick)} (after 200 warm-up)")
    print(f"cascade alone          median {c_med:7.1f} us   p99 {c_p99:7.1f} us")
    print(f"whole tick             median {t_med:7.1f} us   p99 {t_p99:7.1f} us")
    print(f"Drake DiffIK QP alone  median {d_med:7.1f} us   p99 {d_p99:7.1f} us")
    print(f"kinematics + DiffIK    median {dt_med:7.1f} us")
    print(f"ratio cascade / DiffIK QP            {c_med / d_med:5.2f}")
    print(f"ratio whole tick / kinematics+DiffIK {t_med / dt_med:5.2f}")
    try:
        from hqp_scaling import scaling_table  # same folder

        scaling_table()  # prints itself
    except ImportError:
        pass
    print(
        json.dumps(
            {
                "cascade_median_us": round(c_med, 1),
                "cascade_p99_us": round(c_p99, 1),
                "tick_median_us": round(t_med, 1),
                "tick_p99_us": round(t_p99, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
