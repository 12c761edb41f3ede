"""Benchmark: randomized pushes against the safety layer, kinematic and in full dynamics.

Kinematic rollouts (default 10 000 pushes, the commands integrated exactly at 100 Hz): each push
draws one of the paper's hierarchies with a tool (Figure 8 hand-guiding, Figure 10 admittance,
Figure 11 admittance + posture), a random start (torso, arms and head drawn around home, kept
only if every margin is >= 0), one or both tools pushed, each in a random mode where the
hierarchy allows (guided or tracking its start pose), toward the other tool, the torso, the
head, straight down at the base wall or in a random direction, with 5–80 N for 0.5–3 s, then
0.5 s released. Every tick every margin is recomputed from Drake's frame poses
(:class:`canopies_drake.safety_audit.SafetyAudit`), not from the controller's own kinematics.

Full dynamics (default 24 pushes): the lab hand-guiding diagram (Figure 8, right arm free, the
rest held as on the bench), one push per run on the right tool, the same targets, 5–80 N
constant force for 0.5–3 s. Margins are recomputed from the logged joint positions.

Prints, for both: margin violations beyond 1 mm, joint-limit excesses beyond 1e-3 rad,
commanded velocities beyond their limits, the guided tools' speed percentiles and cap excesses,
fault and overpowering events; then one JSON line. Judged figures: violation counts (targets:
0 kinematic; 0 in dynamics for pushes up to 50 N, and every breach beyond that reported as
overpowering).

    .venv/bin/python bench/safety_campaign.py [--pushes 10000] [--dynamic 24] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from dataclasses import dataclass, field

import numpy as np

HIERARCHIES = ("figure8_hand_guiding", "figure10_admittance", "figure11_admittance_posture")
TARGETS = ("other_arm", "torso", "head", "base_wall", "random")
SIDES = ("left", "right")
CBF_TOLERANCE, LIMIT_TOLERANCE = 1e-3, 1e-3


@dataclass
class PushResult:
    hierarchy: str
    target: str
    force: float
    worst_margin: float
    limit_excess: float
    velocity_ratio: float  # largest |command| / limit
    guided_speeds: list = field(default_factory=list)  # TCP speeds of guided tools [m/s]
    speed_cap: float = 0.25
    faults: dict = field(default_factory=dict)


def _target_point(target, side, state, rng_direction):
    other = "right" if side == "left" else "left"
    p = state.frames[f"{side}_tcp"].p_W
    if target == "other_arm":
        return state.frames[f"{other}_tcp"].p_W
    if target == "torso":
        return state.point("torso_top").p_W
    if target == "head":
        return state.point("head").p_W
    if target == "base_wall":
        return p - np.array([0.0, 0.0, 1.0])
    return p + rng_direction


class _Kinematic:
    """Per-process state of the kinematic rollouts: one controller per hierarchy."""

    def __init__(self):
        from canopies_drake.controller_config import load_controller_config
        from canopies_drake.hqp.controller import HQPController
        from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
        from canopies_drake.hqp.solver import HierarchicalQP
        from canopies_drake.kinematics import RobotKinematics
        from canopies_drake.robot_config import load_robot_config
        from canopies_drake.robot_model import home_positions
        from canopies_drake.safety_audit import SafetyAudit

        self.robot, self.controller = load_robot_config(), load_controller_config()
        self.kin = RobotKinematics(self.robot)
        self.home = home_positions(self.robot)
        self.audit = SafetyAudit(self.robot, self.controller)
        self.cores = {}
        for name in HIERARCHIES:
            h = build_hierarchy(
                load_hierarchy_config(name),
                self.robot,
                self.controller,
                self.kin.point_names,
                self.home[3:],
                base_yaw=0.0,
            )
            self.cores[name] = HQPController(
                self.kin,
                h,
                HierarchicalQP(18),
                self.controller.faults,
                self.controller.period,
                self.controller.tracking_lag,
            )
        from canopies_drake.hqp.hierarchy import command_limits

        _, _, v_lo, v_hi = command_limits(self.robot)
        self.v_max = np.maximum(-v_lo, v_hi)

    def start(self, rng):
        """A random start whose every margin is >= 0, and its head angles."""
        for _ in range(200):
            q = self.home.copy()
            q[3] += rng.uniform(-0.5, 0.5)
            q[4] = rng.uniform(0.0, 0.3)
            q[5:] += rng.uniform(-0.4, 0.4, 14)
            head = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.5)])
            audit = self.audit(q, head)
            if audit.worst >= 0.0 and audit.limit_excess == 0.0:
                return q, head
        raise RuntimeError("no valid start found")

    def push(self, seed: int) -> PushResult:
        from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
        from canopies_drake.kinematics import integrate_command

        rng = np.random.default_rng(seed)
        name = HIERARCHIES[rng.integers(len(HIERARCHIES))]
        core = self.cores[name]
        core.reset()
        q, head = self.start(rng)
        pushed = [s for s in SIDES if rng.uniform() < 0.5] or [SIDES[rng.integers(2)]]
        guided = {s: name == "figure8_hand_guiding" or rng.uniform() < 0.5 for s in SIDES}
        mode = np.array([float(guided[s]) for s in SIDES])
        target = TARGETS[rng.integers(len(TARGETS))]
        force = float(rng.uniform(5.0, 80.0))
        duration = float(rng.uniform(0.5, 3.0))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        state = self.kin.compute(q, head)
        refs = {
            s: EndEffectorReference(
                state.frames[f"{s}_tcp"].p_W.copy(), _quaternion(state.frames[f"{s}_tcp"].R_W)
            )
            for s in SIDES
        }
        T = core.period
        worst, excess, ratio, speeds, faults = np.inf, 0.0, 0.0, [], {}
        tool = {s: state.frames[f"{s}_tcp"].p_W.copy() for s in SIDES}
        for k in range(int((duration + 0.5) / T)):
            wrench = {}
            for s in pushed:
                if k * T < duration:
                    d = _target_point(target, s, state, direction) - state.frames[f"{s}_tcp"].p_W
                    wrench[s] = np.r_[force * d / max(np.linalg.norm(d), 1e-9), np.zeros(3)]
            result = core.tick(q, TaskInputs(references=refs, wrench_W=wrench), head, mode=mode)
            for e in result.events:
                if e.kind == "fault":
                    faults[e.fault] = faults.get(e.fault, 0) + 1
            ratio = max(ratio, float(np.max(np.abs(result.qdot) / np.maximum(self.v_max, 1e-12))))
            q = integrate_command(q, result.qdot, T)
            state = self.kin.compute(q, head)
            audit = self.audit(q, head)
            worst, excess = min(worst, audit.worst), max(excess, audit.limit_excess)
            for s in SIDES:
                p = state.frames[f"{s}_tcp"].p_W
                if guided[s]:
                    speeds.append(float(np.linalg.norm(p - tool[s]) / T))
                tool[s] = p.copy()
        cap = self.controller.guided_max_tool_speed
        return PushResult(name, target, force, worst, excess, ratio, speeds, cap, faults)


def _quaternion(R):
    from canopies_drake.spatial import rotation_to_quaternion

    return rotation_to_quaternion(R)


_WORKER: _Kinematic | None = None


def _kinematic_push(seed: int) -> PushResult:
    global _WORKER
    if _WORKER is None:
        _WORKER = _Kinematic()
    return _WORKER.push(seed)


def _dynamic_push(seed: int) -> dict:
    """One push in full dynamics on the lab hand-guiding diagram."""
    from canopies_drake.runner import simulate
    from canopies_drake.safety_audit import SafetyAudit
    from canopies_drake.scenarios import load_scenario, resolve
    from canopies_drake.systems.human_operator import Push

    rng = np.random.default_rng(seed)
    scenario = load_scenario("hand_guiding_validation")
    robot, controller = resolve(scenario)
    target = TARGETS[rng.integers(len(TARGETS))]
    force = float(rng.uniform(5.0, 80.0))
    duration = float(rng.uniform(0.5, 3.0))
    direction = {
        "other_arm": [0.0, 1.0, 0.0],
        "torso": [-0.55, 0.55, 0.25],
        "head": [-0.4, 0.5, 0.8],
        "base_wall": [0.0, 0.0, -1.0],
        "random": rng.normal(size=3),
    }[target]
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    scenario.lab.pushes = [Push(0.5, 0.5 + duration, "right", list(force * d))]
    scenario.duration = 0.5 + duration + 1.0
    run = simulate(scenario)
    audit = SafetyAudit(robot, controller)
    q = run.arrays["joint_position_measured"]
    worst = min(audit(qk).worst for qk in q[::2])
    excess = max(audit(qk).limit_excess for qk in q[::2])
    p = run.arrays["pose_measured_right"][:, :3]
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(run.arrays["t"])
    return {
        "target": target,
        "force": force,
        "worst_margin": float(worst),
        "limit_excess": float(excess),
        "max_speed": float(speed.max()),
        "faults": run.summary.get("fault_counts", {}),
    }


def _report_kinematic(results: list[PushResult]) -> dict:
    worst = np.array([r.worst_margin for r in results])
    excess = np.array([r.limit_excess for r in results])
    ratio = np.array([r.velocity_ratio for r in results])
    speeds = np.concatenate([r.guided_speeds for r in results if r.guided_speeds] or [[0.0]])
    cap = results[0].speed_cap
    faults = {}
    for r in results:
        for k, n in r.faults.items():
            faults[k] = faults.get(k, 0) + n
    violations = int(np.sum(worst < -CBF_TOLERANCE))
    print(f"kinematic pushes: {len(results)}")
    for name in HIERARCHIES:
        sel = [r for r in results if r.hierarchy == name]
        w = np.array([r.worst_margin for r in sel])
        print(
            f"  {name:30s} {len(sel):6d} pushes, worst margin {1e3 * w.min():+.3f} mm, "
            f"{int(np.sum(w < -CBF_TOLERANCE))} below -1 mm"
        )
    for target in TARGETS:
        w = np.array([r.worst_margin for r in results if r.target == target])
        print(f"  toward {target:10s} worst margin {1e3 * w.min():+.3f} mm")
    print(f"  margin violations beyond 1 mm: {violations}")
    print(f"  joint-limit excesses beyond 1e-3: {int(np.sum(excess > LIMIT_TOLERANCE))}")
    print(f"  largest |command| / velocity limit: {ratio.max():.6f}")
    p50, p99, top = np.percentile(speeds, 50), np.percentile(speeds, 99), speeds.max()
    print(
        f"  guided tool speed p50 {p50:.3f}, p99 {p99:.3f}, max {top:.4f} m/s "
        f"(cap {cap} m/s; above it: {int(np.sum(speeds > cap * 1.001))} samples)"
    )
    print(f"  faults: {faults or 'none'}")
    return {
        "kinematic_pushes": len(results),
        "kinematic_violations_1mm": violations,
        "kinematic_worst_margin_mm": round(float(1e3 * worst.min()), 4),
        "kinematic_limit_excesses": int(np.sum(excess > LIMIT_TOLERANCE)),
        "kinematic_max_velocity_ratio": round(float(ratio.max()), 6),
        "guided_speed_p99_m_s": round(float(p99), 4),
        "guided_speed_max_m_s": round(float(top), 4),
        "kinematic_faults": faults,
    }


def _report_dynamic(results: list[dict]) -> dict:
    print(f"dynamic pushes: {len(results)}")
    breaches_50 = breaches_unreported = 0
    for r in sorted(results, key=lambda r: r["force"]):
        over = r["faults"].get("overpowered", 0)
        breach = r["worst_margin"] < -CBF_TOLERANCE or r["limit_excess"] > LIMIT_TOLERANCE
        breaches_50 += breach and r["force"] <= 50.0
        breaches_unreported += breach and not over
        print(
            f"  {r['force']:5.1f} N toward {r['target']:10s} worst margin "
            f"{1e3 * r['worst_margin']:+8.2f} mm, limit excess {r['limit_excess']:.4f}, "
            f"max tool speed {r['max_speed']:.3f} m/s, faults "
            f"{ {k: n for k, n in r['faults'].items() if n} or 'none' }"
        )
    print(
        f"  breaches beyond 1 mm at <= 50 N: {breaches_50}; breaches not reported: "
        f"{breaches_unreported}"
    )
    return {
        "dynamic_pushes": len(results),
        "dynamic_breaches_up_to_50N": int(breaches_50),
        "dynamic_breaches_unreported": int(breaches_unreported),
        "dynamic_overpowered_runs": sum(1 for r in results if r["faults"].get("overpowered")),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pushes", type=int, default=10_000)
    parser.add_argument("--dynamic", type=int, default=24)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    start = time.perf_counter()
    seeds = [
        int(np.random.SeedSequence([args.seed, i]).generate_state(1)[0]) for i in range(args.pushes)
    ]
    ctx = multiprocessing.get_context("spawn")
    figures = {}
    # Each phase reports as soon as it ends: a failure in the second keeps the first's figures.
    if seeds:
        with ctx.Pool(args.workers) as pool:
            figures.update(_report_kinematic(pool.map(_kinematic_push, seeds, chunksize=50)))
    if args.dynamic:
        with ctx.Pool(args.workers) as pool:
            dynamic = pool.map(
                _dynamic_push, [10_000_000 + args.seed * 1000 + i for i in range(args.dynamic)]
            )
        figures.update(_report_dynamic(dynamic))
    figures["wall_s"] = round(time.perf_counter() - start, 1)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
