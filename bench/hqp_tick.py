"""Benchmark: one control tick of the paper's full hierarchy against Drake's DiffIK, same loop.

Hierarchy: Figure 11 (joint limits | tool speed cap | self-collisions + virtual wall |
admittance of both end effectors | preferred posture) on the project's robot. Both tool
references move on 6 cm circles while a kinematic rollout integrates the project's commands,
so the active sets change from tick to tick. Every tick of the loop runs, in this order and
each timed by **thread CPU time** (``time.thread_time_ns``, so that other jobs on the cores
do not count):

1. the project's tick, ``HQPController.tick`` (checks, kinematics, task rows, cascade),
   uninstrumented: the headline figure;
2. Drake's ``DifferentialInverseKinematicsSystem`` (the C++ system) on the same robot (the
   model of ``robot.model_url``, parsed with the project's parser into a ``RobotDiagram``):
   two tool poses at ``{side}_cp_5`` (which coincide with ``{side}_tcp``) targeting the same
   references, joint centering on the home pose, the plant's velocity limits, 19 active DOFs
   (base x, y, yaw, torso, both arms); its output port evaluated on this tick's positions;
3. the same with a ``CollisionConstraint`` (2 cm) through a ``SceneGraphCollisionChecker``
   whose self-collision filter is lifted (the SDF's ``robot_self`` group ignores itself; the
   bench re-filters bodies joined by one joint and bodies no active joint moves apart), with
   the influence distance whose row count at home is nearest the project's safety level
   (``--influence`` overrides it);
4. the legacy ``DoDifferentialInverseKinematics`` (the project's kinematics for J, one QP);
5. a second, instrumented copy of the project's controller (a clock shim in
   ``hqp.controller``/``hqp.solver`` and a timed ``daqp.Model``), for the breakdown
   kinematics / rows / cascade / inside daqp (instrumentation costs ~0.6 µs per clock read, so
   the headline comes from 1.);
6. ``HQPControllerSystem`` in a diagram of its own, fixed inputs, one ``Simulator.AdvanceTo``
   of one control period: the wrapper and the simulator step on top of the core tick (the
   part that the tick figures of ``summary.json`` leave out).

Drake's OSQP prints a line per solve; the C-level stdout goes to /dev/null during the loop.
Then, on the levels recorded from 5. (deep copies), a second loop times, interleaved, the
project's cascade (``HierarchicalQP.solve``) against a bare daqp cascade on the same rows (a
``daqp.Model`` per level, set up once and updated: box levels as simple bounds, inequality
rows hard, equality rows folded into the cost, each solved level fixed with the same 1e-6
relaxation) and against daqp's own hierarchical mode (``break_points``, one call; it
normalises rows, so its optimum differs from Eq. (10)'s).

    PYTHONPATH=. .venv/bin/python bench/hqp_tick.py [--ticks 3000] [--influence 0.4]

Targets (issue 15), one core: project tick median <= 150 µs and p99 <= 500 µs; project /
DiffIK (no collision) <= 0.9; cascade / bare daqp <= 1.5, judged against the faster of the
two daqp references. Ends with one JSON line of
every figure and ratio and the clock each is judged on.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import types

import daqp
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Role
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsSystem,
    DoDifferentialInverseKinematics,
)
from pydrake.multibody.math import SpatialVelocity
from pydrake.multibody.tree import BodyIndex
from pydrake.planning import DofMask, JointLimits, RobotDiagramBuilder, SceneGraphCollisionChecker
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BusValue, DiagramBuilder

import canopies_drake.hqp.controller as controller_module
import canopies_drake.hqp.solver as solver_module
from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.controller import HQPController
from canopies_drake.hqp.hierarchy import build_hierarchy, command_limits, load_hierarchy_config
from canopies_drake.hqp.solver import HierarchicalQP, Level
from canopies_drake.hqp.tasks import EndEffectorReference, TaskInputs
from canopies_drake.joint_order import MEASURED_JOINTS, SIDES
from canopies_drake.kinematics import RobotKinematics, integrate_command
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions, make_parser, robot_index_map
from canopies_drake.spatial import rotation_to_quaternion
from canopies_drake.systems.hqp_controller import HQPControllerSystem

TARGET_MEDIAN_US, TARGET_P99_US, TARGET_RATIO, TARGET_CASCADE_RATIO = 150.0, 500.0, 0.9, 1.5
WARMUP = 200
HIERARCHY = "figure11_admittance_posture"
#: The project's fixed-row relaxation and damping, for the bare cascade.
TOLERANCE, DAMPING = 1e-6, solver_module.DEFAULT_DAMPING
_clock = time.thread_time_ns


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


def stats(ns) -> dict:
    """Median, p99 and mean [µs] of samples in ns."""
    us = np.asarray(ns, float) / 1e3
    return {
        "median_us": round(float(np.median(us)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "mean_us": round(float(np.mean(us)), 1),
    }


# --- instrumentation of the second project controller -------------------------------------


class _DaqpTimer:
    """Thread CPU time spent inside daqp (setup, update, solve) since the last ``take``."""

    ns = 0

    @classmethod
    def take(cls) -> int:
        ns, cls.ns = cls.ns, 0
        return ns


class _TimedModel(daqp.Model):
    def setup(self, *args, **kwargs):
        t0 = _clock()
        try:
            return super().setup(*args, **kwargs)
        finally:
            _DaqpTimer.ns += _clock() - t0

    def update(self, *args, **kwargs):
        t0 = _clock()
        try:
            return super().update(*args, **kwargs)
        finally:
            _DaqpTimer.ns += _clock() - t0

    def solve(self):
        t0 = _clock()
        try:
            return super().solve()
        finally:
            _DaqpTimer.ns += _clock() - t0


#: What the instrumented controller sees as ``time`` and ``daqp``: thread CPU time for
#: ``perf_counter`` (the controller's breakdown and the solver's level times), timed models.
_THREAD_TIME = types.SimpleNamespace(perf_counter=time.thread_time)
_TIMED_DAQP = types.SimpleNamespace(Model=_TimedModel)


@contextlib.contextmanager
def instrumented():
    saved = controller_module.time, solver_module.time, solver_module.daqp
    controller_module.time, solver_module.time, solver_module.daqp = (
        _THREAD_TIME,
        _THREAD_TIME,
        _TIMED_DAQP,
    )
    try:
        yield
    finally:
        controller_module.time, solver_module.time, solver_module.daqp = saved


@contextlib.contextmanager
def c_stdout_silenced():
    """fd 1 to /dev/null (OSQP, inside Drake, prints a line per solve)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)


# --- the project's controller ---------------------------------------------------------------


def make_core(robot, controller, home):
    kin = RobotKinematics(robot)
    hierarchy = build_hierarchy(
        load_hierarchy_config(HIERARCHY), robot, controller, kin.point_names, home[3:]
    )
    return HQPController(kin, hierarchy, HierarchicalQP(18))


class Recorder:
    """Wraps ``HierarchicalQP.solve`` to keep this tick's levels (copied after the tick)."""

    def __init__(self, solver: HierarchicalQP):
        self._solve = solver.solve
        self.levels = None
        solver.solve = self

    def __call__(self, levels):
        self.levels = levels
        return self._solve(levels)

    def copy(self) -> list[Level]:
        out = []
        for lv in self.levels:
            weight = lv.slack_weight
            weight = weight if isinstance(weight, float) else np.array(weight)
            cost = None if lv.cost is None else lv.cost.copy()
            out.append(Level(lv.A.copy(), lv.lower.copy(), lv.upper.copy(), lv.name, weight, cost))
        return out


# --- Drake's DiffIK on the same robot ------------------------------------------------------


class DiffIKPeer:
    """``DifferentialInverseKinematicsSystem`` on the robot's model, with or without the
    collision constraint; :meth:`tick` sets the inputs (untimed) and evaluates the command."""

    def __init__(self, robot, home, influence: float | None):
        builder = RobotDiagramBuilder(0.0)
        (self.instance,) = make_parser(builder.plant()).AddModels(url=robot.model_url)
        builder.plant().Finalize()
        self.diagram = builder.Build()
        plant = self.plant = self.diagram.plant()
        self.iq, _ = robot_index_map(plant, self.instance, MEASURED_JOINTS)
        self.checker = SceneGraphCollisionChecker(
            model=self.diagram,
            robot_model_instances=[self.instance],
            edge_step_size=0.05,
            env_collision_padding=0.0,
            self_collision_padding=0.0,
        )
        self.self_pairs = self._lift_self_filter()
        active = np.zeros(plant.num_positions(), bool)
        active[self.iq] = True
        mask = DofMask(active.tolist())
        DIK = DifferentialInverseKinematicsSystem
        recipe = DIK.Recipe()
        recipe.AddIngredient(DIK.LeastSquaresCost(DIK.LeastSquaresCost.Config()))
        recipe.AddIngredient(DIK.JointCenteringCost(DIK.JointCenteringCost.Config()))
        recipe.AddIngredient(
            DIK.JointVelocityLimitConstraint(
                DIK.JointVelocityLimitConstraint.Config(), JointLimits(plant, mask)
            )
        )
        if influence is not None:
            config = DIK.CollisionConstraint.Config()
            config.safety_distance, config.influence_distance = 0.02, influence
            recipe.AddIngredient(DIK.CollisionConstraint(config))
        self.influence = influence
        limit = SpatialVelocity(np.full(3, 2.0), np.full(3, 1.0))  # [ω; v], never binding here
        self.system = DIK(recipe, "world", self.checker, mask, 0.01, 1.0, limit)
        self.context = self.system.CreateDefaultContext()
        self.q_full = plant.GetPositions(plant.CreateDefaultContext())
        self.q_full[self.iq] = home
        self.system.get_input_port_nominal_posture().FixValue(self.context, self.q_full.copy())
        name = plant.GetModelInstanceName(self.instance)
        self.frames = {s: f"{name}::{s}_cp_5" for s in SIDES}
        self.output = self.system.get_output_port_commanded_velocity()

    def _lift_self_filter(self) -> int:
        """Unfilters robot body pairs that an active joint moves apart, unless one joint joins
        them; returns the unfiltered pairs of bodies with proximity geometry."""
        plant, checker = self.plant, self.checker
        active = {plant.GetJointByName(n, self.instance).index() for n in MEASURED_JOINTS}
        parent = {}
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            parent[int(joint.child_body().index())] = (int(joint.parent_body().index()), index)

        def chain(body):  # [(body, joint to its parent), ...] up to the world
            out = []
            while body in parent:
                out.append((body, parent[body][1]))
                body = parent[body][0]
            return out

        def joints_between(a, b):
            ca, cb = chain(a), chain(b)
            above_b = {b} | {parent[x][0] for x, _ in cb}
            common = next((x for x in [a] + [parent[x][0] for x, _ in ca] if x in above_b), 0)
            joints = []
            for c in (ca, cb):
                for body, joint in c:
                    if body == common:
                        break
                    joints.append(joint)
            return joints

        F = checker.GetFilteredCollisionMatrix().copy()
        bodies = [int(b) for b in plant.GetBodyIndices(self.instance)]
        for i, a in enumerate(bodies):
            for b in bodies[i + 1 :]:
                joints = joints_between(a, b)
                moved = any(j in active for j in joints)
                F[a, b] = F[b, a] = 0 if moved and len(joints) > 1 else 1
        checker.SetCollisionFilterMatrix(F)
        inspector = self.diagram.scene_graph().model_inspector()
        geometric = [
            b
            for b in bodies
            if inspector.GetGeometries(plant.GetBodyFrameIdOrThrow(BodyIndex(b)), Role.kProximity)
        ]
        F = checker.GetFilteredCollisionMatrix()
        return sum(F[a, b] == 0 for i, a in enumerate(geometric) for b in geometric[i + 1 :])

    def rows_at(self, q: np.ndarray, influence: float) -> int:
        self.q_full[self.iq] = q
        return self.checker.CalcRobotClearance(self.q_full, influence).size()

    def set_inputs(self, q: np.ndarray, refs) -> None:
        self.q_full[self.iq] = q
        self.system.get_input_port_position().FixValue(self.context, self.q_full)
        bus = BusValue()
        for s in SIDES:
            ref = refs[s]
            X = RigidTransform(_quaternion(ref.quaternion_wxyz), ref.p)
            bus.Set(self.frames[s], AbstractValue.Make(X))
        self.system.get_input_port_desired_cartesian_poses().FixValue(
            self.context, AbstractValue.Make(bus)
        )

    def tick(self) -> tuple[int, np.ndarray]:
        t0 = _clock()
        v = self.output.Eval(self.context)
        return _clock() - t0, v


def _quaternion(wxyz):
    from pydrake.common.eigen_geometry import Quaternion

    q = np.asarray(wxyz, float)
    return Quaternion(q / np.linalg.norm(q))


def pick_influence(peer: DiffIKPeer, home, target_rows: int) -> tuple[float, dict]:
    """The influence distance (0.05 m grid) whose row count at home is nearest ``target_rows``."""
    counts = {round(d, 2): peer.rows_at(home, d) for d in np.arange(0.05, 1.01, 0.05)}
    best = min(counts, key=lambda d: (abs(counts[d] - target_rows), d))
    return best, counts


# --- the wrapper: HQPControllerSystem in a diagram, one simulator step per tick -------------


class WrapperPeer:
    def __init__(self, robot, controller, home):
        builder = DiagramBuilder()
        self.system = builder.AddSystem(HQPControllerSystem(robot, controller, home, HIERARCHY))
        for i in range(self.system.num_input_ports()):
            port = self.system.get_input_port(i)
            builder.ExportInput(port, port.get_name())
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.period = controller.period
        d = self.diagram
        self.fixed = {}
        for name, value in (
            ("joint_position_measured", home),
            ("head_position_measured", np.zeros(2)),
            ("mode", np.zeros(2)),
        ) + tuple((f"wrench_W_external_{s}", np.zeros(6)) for s in SIDES):
            self.fixed[name] = d.GetInputPort(name).FixValue(self.context, value)
        for s in SIDES:
            for name, size in ((f"pose_desired_{s}", 7), (f"V_WE_desired_{s}", 6)):
                self.fixed[name] = d.GetInputPort(name).FixValue(self.context, np.zeros(size))
            self.fixed[f"A_WE_desired_{s}"] = d.GetInputPort(f"A_WE_desired_{s}").FixValue(
                self.context, np.zeros(6)
            )
        core = self.system._core
        self.inner_ns, self.inner_ticks = 0, 0
        tick = core.tick

        def timed_tick(*args, **kwargs):
            t0 = _clock()
            try:
                return tick(*args, **kwargs)
            finally:
                self.inner_ns += _clock() - t0
                self.inner_ticks += 1

        core.tick = timed_tick
        self.simulator.Initialize()
        # Half a period in: the t = 0 tick (which only primes) is behind, and each later
        # AdvanceTo by one period crosses exactly one tick time, whichever side of a step's
        # boundary the simulator handles an event on.
        self.simulator.AdvanceTo(0.5 * self.period)

    def set_inputs(self, q, refs) -> None:
        self.fixed["joint_position_measured"].GetMutableData().get_mutable_value().SetFromVector(q)
        for s in SIDES:
            ref = refs[s]
            self.fixed[f"pose_desired_{s}"].GetMutableData().get_mutable_value().SetFromVector(
                np.r_[ref.p, ref.quaternion_wxyz]
            )
            self.fixed[f"V_WE_desired_{s}"].GetMutableData().get_mutable_value().SetFromVector(
                ref.velocity
            )
            self.fixed[f"A_WE_desired_{s}"].GetMutableData().get_mutable_value().SetFromVector(
                ref.acceleration
            )

    def tick(self) -> tuple[int, int]:
        """(thread ns of one AdvanceTo over one period, thread ns of the core tick inside)."""
        self.inner_ns, ticks = 0, self.inner_ticks
        target = self.context.get_time() + self.period
        t0 = _clock()
        self.simulator.AdvanceTo(target)
        total = _clock() - t0
        if self.inner_ticks - ticks != 1:
            raise RuntimeError(f"{self.inner_ticks - ticks} controller ticks in one step")
        return total, self.inner_ns


# --- the bare daqp cascade on recorded rows --------------------------------------------------


class BareCascade:
    """A minimal Eq.-(10)-shaped cascade straight on daqp: box levels become simple bounds,
    unbounded levels are skipped, inequality rows are hard, equality rows are folded into the
    cost (``damping I + 2 Aᵀ W A``), and each solved level is fixed (inequalities widened by
    the tolerance, equalities as a ±tolerance band around their value). One persistent
    ``daqp.Model`` per level position, updated in place (the project keeps its models too).
    No fallbacks: a failed level counts in ``failures`` and ends the cascade with the last
    iterate."""

    def __init__(self, n: int):
        self.n = n
        self.models: dict[int, tuple[daqp.Model, tuple]] = {}
        self.failures = 0
        self.settings = {"primal_tol": 0.1 * TOLERANCE}

    def solve(self, levels: list[Level]) -> np.ndarray:
        n = self.n
        L, U = np.full(n, -np.inf), np.full(n, np.inf)
        fixed_A, fixed_lo, fixed_up = [], [], []
        qd = np.zeros(n)
        for i, lv in enumerate(levels):
            if lv.unbounded or lv.A.shape[0] == 0:
                continue
            lower, upper = lv.lower, lv.upper
            if lv.has_crossed_bounds:
                lower, upper = np.minimum(lower, upper), np.maximum(lower, upper)
            eq = lower == upper
            if lv.box_index is not None and not eq.any():
                # A box level first in line is met inside the bounds it sets; the damped
                # optimum of a box alone is the point of the box nearest zero.
                j = lv.box_index
                np.maximum.at(L, j, lower - TOLERANCE)
                np.minimum.at(U, j, upper + TOLERANCE)
                qd = np.clip(qd, L, U)
                continue
            w = lv.slack_weight
            Ae, be = lv.A[eq], lower[eq]
            we = w[eq] if isinstance(w, np.ndarray) else w
            H = DAMPING * np.eye(n) + 2.0 * (Ae.T * we) @ Ae
            if lv.cost is not None:
                H[np.diag_indices(n)] += lv.cost
            f = -2.0 * (Ae.T * we) @ be
            Ai, li, ui = lv.A[~eq], lower[~eq], upper[~eq]
            A = np.vstack(fixed_A + [Ai]) if fixed_A or len(Ai) else np.zeros((0, n))
            lo = np.concatenate([L] + fixed_lo + [li])
            up = np.concatenate([U] + fixed_up + [ui])
            x = self._solve(i, H, f, A, lo, up)
            if x is None:
                self.failures += 1
                return qd
            qd = x
            if len(Ai):
                fixed_A.append(Ai)
                fixed_lo.append(li - TOLERANCE)
                fixed_up.append(ui + TOLERANCE)
            if len(Ae):
                value = Ae @ qd
                fixed_A.append(Ae)
                fixed_lo.append(value - TOLERANCE)
                fixed_up.append(value + TOLERANCE)
        return qd

    def _solve(self, i, H, f, A, lo, up):
        sense = np.zeros(lo.shape[0], dtype=np.intc)
        shape = (A.shape[0], lo.shape[0])
        entry = self.models.get(i)
        if entry is not None and entry[1] == shape:
            model = entry[0]
            flag = model.update(H=H, f=f, A=A if A.shape[0] else None, bupper=up, blower=lo)
        else:
            model = daqp.Model()
            model.settings = self.settings
            flag = model.setup(H, f, A, up, lo, sense)[0]
            self.models[i] = (model, shape)
        if flag < 0:
            del self.models[i]
            return None
        x, _, exitflag, _ = model.solve()
        if exitflag < 1:
            del self.models[i]
            return None
        return x


def native_hierarchy(levels: list[Level], n: int):
    """daqp's hierarchical mode: every bounded level's rows soft (sense 8), one break point
    per level, no cost (daqp's own regularisation); returns x or None."""
    kept = [lv for lv in levels if not lv.unbounded and lv.A.shape[0]]
    A = np.vstack([lv.A for lv in kept])
    lower = np.concatenate([np.minimum(lv.lower, lv.upper) for lv in kept])
    upper = np.concatenate([np.maximum(lv.lower, lv.upper) for lv in kept])
    sense = np.full(A.shape[0], 8, dtype=np.intc)
    breaks = np.cumsum([lv.A.shape[0] for lv in kept]).astype(np.intc)
    x, _, exitflag, _ = daqp.solve(None, None, A, upper, lower, sense, breaks)
    return x if exitflag >= 1 else None


# --- the loops -------------------------------------------------------------------------------


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument(
        "--influence",
        type=float,
        default=None,
        help="DiffIK collision influence distance [m] (default: rows nearest the safety level)",
    )
    args = parser.parse_args()
    if args.ticks < 10:
        parser.error("--ticks: expected at least 10")

    robot, controller = load_robot_config(), load_controller_config()
    home = home_positions(robot)
    T = controller.period
    core = make_core(robot, controller, home)
    s0 = core.kinematics.compute(home)
    start = {
        s: (s0.frames[f"{s}_tcp"].p_W.copy(), rotation_to_quaternion(s0.frames[f"{s}_tcp"].R_W))
        for s in SIDES
    }
    with instrumented():  # its daqp models are created here, so they are the timed ones
        timed_core = make_core(robot, controller, home)
        timed_core.tick(home, TaskInputs(references=circle_references(start, 0.0)))
    timed_core.reset()
    recorder = Recorder(timed_core.solver)
    levels0 = timed_core.hierarchy.levels(s0, TaskInputs(references=circle_references(start, 0)))
    rows = {lv.name: lv.A.shape[0] for lv in levels0}
    safety_rows = rows.get("safety", 0)

    plain = DiffIKPeer(robot, home, None)
    probe = DiffIKPeer(robot, home, None)
    influence, counts = (args.influence, None)
    if influence is None:
        influence, counts = pick_influence(probe, home, safety_rows)
    collide = DiffIKPeer(robot, home, influence)
    wrapper = WrapperPeer(robot, controller, home)

    q_lo, q_hi, v_lo, v_hi = command_limits(robot)
    legacy = DifferentialInverseKinematicsParameters(18, 18)
    legacy.set_time_step(T)
    legacy.set_joint_position_limits(
        (np.where(np.isfinite(q_lo), q_lo, -1e6), np.where(np.isfinite(q_hi), q_hi, 1e6))
    )
    legacy.set_joint_velocity_limits((v_lo, v_hi))
    legacy.set_nominal_joint_position(np.r_[0.0, home[2:]])

    names = (
        "project",
        "diffik",
        "diffik_collision",
        "legacy",
        "wrapper_step",
        "wrapper_inner",
        "kinematics",
        "rows",
        "cascade",
        "daqp",
        "instrumented_total",
    )
    t = {k: [] for k in names}
    collision_rows, recorded, level_ns = [], [], []
    q = home.copy()
    cpu0, thread0 = time.process_time_ns(), time.thread_time_ns()
    with c_stdout_silenced():
        for k in range(args.ticks + WARMUP):
            refs = circle_references(start, k * T)
            keep = k >= WARMUP
            # 1. the project's tick, uninstrumented
            inputs = TaskInputs(references=refs)
            t0 = _clock()
            result = core.tick(q, inputs)
            project_ns = _clock() - t0
            # 2. and 3. DiffIK, without and with collision rows
            plain.set_inputs(q, refs)
            diffik_ns, _ = plain.tick()
            collide.set_inputs(q, refs)
            collide_ns, _ = collide.tick()
            # 4. legacy DiffIK: the project's kinematics for J, one QP
            t0 = _clock()
            state = core.kinematics.compute(q)
            J = np.vstack([state.frames[f"{s}_tcp"].J_W for s in SIDES])
            V = np.concatenate(
                [
                    refs[s].velocity
                    + np.r_[5.0 * (refs[s].p - state.frames[f"{s}_tcp"].p_W), np.zeros(3)]
                    for s in SIDES
                ]
            )
            DoDifferentialInverseKinematics(np.r_[0.0, q[2:]], np.zeros(18), V, J, legacy)
            legacy_ns = _clock() - t0
            # 5. the instrumented copy: the breakdown and the recorded levels
            with instrumented():
                _DaqpTimer.take()
                t0 = _clock()
                timed = timed_core.tick(q, TaskInputs(references=refs))
                timed_ns = _clock() - t0
                daqp_ns = _DaqpTimer.take()
            # 6. the wrapper and one simulator step
            wrapper.set_inputs(q, refs)
            step_ns, inner_ns = wrapper.tick()
            if keep:
                t["project"].append(project_ns)
                t["diffik"].append(diffik_ns)
                t["diffik_collision"].append(collide_ns)
                t["legacy"].append(legacy_ns)
                t["wrapper_step"].append(step_ns)
                t["wrapper_inner"].append(inner_ns)
                for part in ("kinematics", "rows", "cascade"):
                    t[part].append(timed.times_s[part] * 1e9)
                t["daqp"].append(daqp_ns)
                t["instrumented_total"].append(timed_ns)
                level_ns.append(np.asarray(timed.solution.level_times_s) * 1e9)
                recorded.append(recorder.copy())
                if k % 10 == 0:
                    collision_rows.append(collide.rows_at(q, influence))
            q = integrate_command(q, result.qdot, T)
    other_threads_ms = (time.process_time_ns() - cpu0 - (time.thread_time_ns() - thread0)) / 1e6

    # The cascade against bare daqp on the recorded rows, interleaved, by thread CPU time.
    cascade = HierarchicalQP(18)
    bare = BareCascade(18)
    c = {"project_cascade": [], "bare_daqp": [], "daqp_hierarchical": []}
    differences, native_failures = [], 0
    for levels in recorded:
        t0 = _clock()
        solution = cascade.solve(levels)
        t1 = _clock()
        qd_bare = bare.solve(levels)
        t2 = _clock()
        x = native_hierarchy(levels, 18)
        t3 = _clock()
        c["project_cascade"].append(t1 - t0)
        c["bare_daqp"].append(t2 - t1)
        c["daqp_hierarchical"].append(t3 - t2)
        native_failures += x is None
        differences.append(float(np.abs(solution.qdot - qd_bare).max()))

    figures = {k: stats(v) for k, v in t.items()}
    per_level = dict(zip(rows, (stats(v) for v in np.array(level_ns).T), strict=True))
    wrapper_over = stats(np.subtract(t["wrapper_step"], t["wrapper_inner"]))
    cascade_figures = {k: stats(v) for k, v in c.items()}
    p, d, dc, lg = (
        figures[k]["median_us"] for k in ("project", "diffik", "diffik_collision", "legacy")
    )
    cm = cascade_figures["project_cascade"]["median_us"]
    fastest = min(cascade_figures[k]["median_us"] for k in ("bare_daqp", "daqp_hierarchical"))
    ratios = {
        "project_over_diffik": round(p / d, 3),
        "project_over_diffik_collision": round(p / dc, 3),
        "project_over_legacy": round(p / lg, 3),
        "cascade_over_bare_daqp": round(cm / cascade_figures["bare_daqp"]["median_us"], 3),
        "cascade_over_daqp_hierarchical": round(
            cm / cascade_figures["daqp_hierarchical"]["median_us"], 3
        ),
        # Judged against the faster of the two bare references: the stricter reading.
        "cascade_over_fastest_daqp": round(cm / fastest, 3),
    }
    # Same-loop ratios tick by tick, as a check on the ratio of medians.
    per_tick = np.divide(t["project"], t["diffik"])

    n = len(t["project"])
    print(f"hierarchy: {' | '.join(f'{k} ({m} rows)' for k, m in rows.items())}")
    print(
        f"ticks measured: {n} (after {WARMUP} warm-up), interleaved in one loop; clock: thread "
        f"CPU time (time.thread_time_ns); load average "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs"
    )
    print(
        f"DiffIK collision constraint: influence {influence:.2f} m, rows median "
        f"{np.median(collision_rows):.0f} (min {min(collision_rows)}, max {max(collision_rows)}) "
        f"against {safety_rows} safety rows; {probe.self_pairs} self pairs with geometry"
    )
    if counts:
        print(
            "  rows at home by influence distance: "
            + ", ".join(f"{k:.2f} m {v}" for k, v in counts.items() if v <= 2 * max(safety_rows, 1))
        )
    print(f"CPU of other threads of this process during the loop: {other_threads_ms:.1f} ms")
    print()
    print(f"{'per tick (thread CPU time)':<52} {'median':>8} {'p99':>8} {'mean':>8}  us")

    def line(label, f):
        print(f"{label:<52} {f['median_us']:8.1f} {f['p99_us']:8.1f} {f['mean_us']:8.1f}")

    line("project tick (checks+kinematics+rows+cascade)", figures["project"])
    line("  DiffIK system, no collision", figures["diffik"])
    line(f"  DiffIK system + CollisionConstraint ({influence:.2f} m)", figures["diffik_collision"])
    line("  legacy DoDifferentialInverseKinematics (+kinematics)", figures["legacy"])
    print("instrumented copy of the project tick:")
    line("  total (instrumentation included)", figures["instrumented_total"])
    line("  checks + kinematics", figures["kinematics"])
    line("  task rows", figures["rows"])
    line("  cascade (+ fault monitor)", figures["cascade"])
    line("    of which inside daqp", figures["daqp"])
    for name, f in per_level.items():
        line(f"    level {name} (assembly, QP, slack)", f)
    print("HQPControllerSystem in a diagram, one Simulator.AdvanceTo(+period):")
    line("  whole step", figures["wrapper_step"])
    line("  core tick inside it", figures["wrapper_inner"])
    line("  wrapper + simulator step (difference, per tick)", wrapper_over)
    print(f"recorded levels, {len(recorded)} ticks, interleaved:")
    line("  project cascade (HierarchicalQP.solve)", cascade_figures["project_cascade"])
    line("  bare daqp cascade (a Model per level)", cascade_figures["bare_daqp"])
    line("  daqp hierarchical mode (break_points)", cascade_figures["daqp_hierarchical"])
    print(
        f"  bare cascade failures {bare.failures}, hierarchical failures {native_failures}; "
        f"|qd project - qd bare| median {np.median(differences):.2e}, max "
        f"{max(differences):.2e} rad/s"
    )
    print()
    ok = {
        "tick_median": figures["project"]["median_us"] <= TARGET_MEDIAN_US,
        "tick_p99": figures["project"]["p99_us"] <= TARGET_P99_US,
        "ratio_diffik": ratios["project_over_diffik"] <= TARGET_RATIO,
        "cascade_over_daqp": ratios["cascade_over_fastest_daqp"] <= TARGET_CASCADE_RATIO,
    }
    verdict = {True: "met", False: "NOT met"}
    print(
        f"target tick median <= {TARGET_MEDIAN_US:.0f} us: {figures['project']['median_us']:.1f}"
        f" {verdict[ok['tick_median']]}; p99 <= {TARGET_P99_US:.0f} us: "
        f"{figures['project']['p99_us']:.1f} {verdict[ok['tick_p99']]}"
    )
    print(
        f"ratio project / DiffIK (medians) {ratios['project_over_diffik']:.2f} (target <= "
        f"{TARGET_RATIO}: {verdict[ok['ratio_diffik']]}; tick by tick median "
        f"{np.median(per_tick):.2f}); / DiffIK with collision "
        f"{ratios['project_over_diffik_collision']:.2f}; / legacy "
        f"{ratios['project_over_legacy']:.2f}"
    )
    print(
        f"ratio cascade / the faster daqp reference {ratios['cascade_over_fastest_daqp']:.2f} "
        f"(target <= {TARGET_CASCADE_RATIO}: {verdict[ok['cascade_over_daqp']]}); / bare "
        f"cascade {ratios['cascade_over_bare_daqp']:.2f}, / daqp hierarchical "
        f"{ratios['cascade_over_daqp_hierarchical']:.2f}"
    )
    # controller.rate_hz = 1000: the tick and its wrapper's share of the 1 ms period.
    khz_p99 = figures["project"]["p99_us"] + wrapper_over["p99_us"]
    print(
        f"at 1 kHz (controller.rate_hz=1000): tick p99 + wrapper and step p99 = {khz_p99:.0f} us"
        f" of the 1000 us period ({khz_p99 / 10:.0f} %)"
    )
    print(
        json.dumps(
            {
                "clock": "thread CPU time (time.thread_time_ns), every figure",
                "khz_p99_share_of_period": round(khz_p99 / 1000.0, 3),
                "ticks": n,
                "load_average": [round(x, 2) for x in os.getloadavg()],
                "rows": rows,
                "diffik_collision_influence_m": influence,
                "diffik_collision_rows_median": float(np.median(collision_rows)),
                "tick": figures,
                "cascade_levels": per_level,
                "wrapper_plus_simulator_step": wrapper_over,
                "cascade_on_recorded_rows": cascade_figures,
                "bare_failures": bare.failures,
                "qd_difference_max": max(differences),
                "ratios": ratios,
                "ratio_project_over_diffik_per_tick_median": round(float(np.median(per_tick)), 3),
                "other_threads_cpu_ms": round(other_threads_ms, 1),
                "targets": {
                    "tick_median_us": TARGET_MEDIAN_US,
                    "tick_p99_us": TARGET_P99_US,
                    "project_over_diffik": TARGET_RATIO,
                    "cascade_over_fastest_daqp": TARGET_CASCADE_RATIO,
                },
                "met": ok,
            }
        )
    )


if __name__ == "__main__":
    main()
