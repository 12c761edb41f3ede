"""The HQP cascade of Eq. (10) against independent references, and its robustness guarantees."""

import ast
import inspect
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from canopies_drake.hqp import HierarchicalQP, HQPStatus, Level, LevelStatus
from canopies_drake.hqp import solver as solver_module

DEFAULTS = HierarchicalQP(1)


# --- independent references -------------------------------------------------------------------


def pinv(M: np.ndarray, cutoff: float = 1e-9) -> np.ndarray:
    """Pseudo-inverse with an absolute singular-value cutoff: a projected Jacobian that is zero
    up to round-off (a task fully in conflict) must count as rank 0."""
    U, S, Vt = np.linalg.svd(M, full_matrices=False)
    keep = S > cutoff
    return (Vt[keep].T / S[keep]) @ U[:, keep].T


def null_space_cascade(tasks):
    """Classic recursive null-space projection: qd_k = qd_{k-1} + pinv(J_k N)(b_k - J_k qd_{k-1}).

    Returns the command and the smallest nonzero singular value of the projected Jacobians."""
    n = tasks[0][0].shape[1]
    qd, N, sigma_min = np.zeros(n), np.eye(n), np.inf
    for J, b in tasks:
        JN = J @ N
        sigma = np.linalg.svd(JN, compute_uv=False)
        if (sigma > 1e-9).any():
            sigma_min = min(sigma_min, sigma[sigma > 1e-9].min())
        JN_pinv = pinv(JN)
        qd = qd + JN_pinv @ (b - J @ qd)
        N = N - JN_pinv @ JN
    return qd, sigma_min


def lexicographic_reference(levels, band=1e-8):
    """Exact lexicographic violations: level i minimises ||w_i||^2 without damping, every level
    above pinned at its own optimal slack (within +-band), by Clarabel's interior point."""
    n = levels[0].n
    pinned, violations = [], []
    for i, level in enumerate(levels):
        prog = MathematicalProgram()
        qd = prog.NewContinuousVariables(n)
        for above, w_above in zip(levels[:i], pinned, strict=True):
            prog.AddLinearConstraint(
                above.A, above.lower - w_above - band, above.upper - w_above + band, qd
            )
        w = prog.NewContinuousVariables(level.m)
        prog.AddLinearConstraint(
            np.hstack([level.A, np.eye(level.m)]), level.lower, level.upper, np.r_[qd, w]
        )
        prog.AddQuadraticCost(2 * np.eye(level.m), np.zeros(level.m), w, is_convex=True)
        result = ClarabelSolver().Solve(prog)
        assert result.is_success(), result.get_solution_result()
        value = level.A @ result.GetSolution(qd)
        slack = np.clip(value, level.lower, level.upper) - value
        pinned.append(slack)
        violations.append(np.linalg.norm(slack))
    return np.array(violations)


# --- random instances -------------------------------------------------------------------------


def equality_tasks(seed: int, n: int = 7):
    """Three equality tasks, 10 rows on 7 joints: the second is rank deficient and cannot be met
    (on every third seed it lies entirely in the row space of the first), so the third can only
    be met when the second took no joints."""
    rng = np.random.default_rng(seed)
    J1 = rng.standard_normal((3, n))
    J2 = rng.standard_normal((3, 2)) @ rng.standard_normal((2, n))
    if seed % 3 == 0:
        J2 = rng.standard_normal((3, 3)) @ J1
    J3 = rng.standard_normal((4, n))
    return [(J, rng.standard_normal(J.shape[0])) for J in (J1, J2, J3)]


def mixed_hierarchy(seed: int, n: int = 6):
    """Box, one-sided walls (infeasible on odd seeds), a band, an unreachable task, a posture."""
    rng = np.random.default_rng(seed)
    box_lower, box_upper = -rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 1.5, n)
    walls, wall_bound = rng.standard_normal((8, n)), rng.standard_normal(8) - 1.5 * (seed % 2)
    band, band_lower = rng.standard_normal((3, n)), rng.standard_normal(3)
    return [
        Level.box(n, box_lower, box_upper, "box"),
        Level(walls, np.full(8, -np.inf), wall_bound, "walls"),
        Level(band, band_lower, band_lower + 0.2, "band"),
        Level.equality(rng.standard_normal((3, n)), 3 * rng.standard_normal(3), "task"),
        Level.equality(np.eye(n), rng.standard_normal(n), "posture"),
    ]


def paper_cascade(seed: int, n: int = 18):
    """The paper's shape: merged joint box (crossed where a joint is more than 0.195 rad past its
    limit), 50 walls (infeasible where a bound is negative), 12 admittance rows, 18 posture."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.2, 2.2, n)
    walls = rng.standard_normal((50, n))
    walls /= np.linalg.norm(walls, axis=1, keepdims=True)
    return [
        Level.box(n, np.maximum(-10 * (q + 2), -1.95), np.minimum(10 * (2 - q), 1.95), "limits"),
        Level(walls, np.full(50, -np.inf), rng.uniform(-0.05, 0.5, 50), "walls"),
        Level.equality(rng.standard_normal((12, n)), 2 * rng.standard_normal(12), "admittance"),
        Level.equality(np.eye(n), rng.standard_normal(n), "posture"),
    ]


# --- 1. equality hierarchies are the null-space projection ------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_equality_hierarchy_matches_null_space_projection(seed):
    tasks = equality_tasks(seed)
    reference, sigma_min = null_space_cascade(tasks)
    solution = HierarchicalQP(7).solve(
        [Level.equality(J, b, f"t{i}") for i, (J, b) in enumerate(tasks)]
    )
    assert solution.ok
    # Damped least squares moves the solution by ~damping / sigma^2 (relative); the +-tolerance
    # bands of relaxed levels by ~tolerance / sigma.
    bound = 2 * DEFAULTS.damping / sigma_min**2 + 10 * DEFAULTS.tolerance / sigma_min
    scale = 1 + np.abs(reference).max()
    assert np.abs(solution.qdot - reference).max() < bound * scale
    residuals = [np.linalg.norm(J @ reference - b) for J, b in tasks]
    assert max(residuals) > 0.1  # some level is in conflict, so the relaxation was exercised
    for residual, status in zip(residuals, solution.level_status, strict=True):
        if residual > 1e-3:
            assert status is LevelStatus.RELAXED
    np.testing.assert_allclose(solution.violations, residuals, atol=bound * scale)


def test_null_space_error_is_set_by_the_damping():
    tasks = equality_tasks(1)
    reference, _ = null_space_cascade(tasks)
    levels = [Level.equality(J, b) for J, b in tasks]
    errors = [
        np.abs(HierarchicalQP(7, damping=d).solve(levels).qdot - reference).max()
        for d in (1e-6, 1e-4)
    ]
    assert errors[0] < 1e-4
    assert errors[1] > 30 * errors[0]


# --- 2. lexicographic optimality against the exact optimum ------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_violations_match_exact_lexicographic_optimum(seed):
    levels = mixed_hierarchy(seed)
    reference = lexicographic_reference(levels)
    solution = HierarchicalQP(6).solve(levels)
    assert solution.ok
    violations = np.array(solution.violations)
    # No level does worse than the exact optimum allows, and none does better by exploiting a
    # higher level beyond the relaxation: both within 1e-4 relative.
    assert np.all(np.abs(violations - reference) <= 1e-4 * reference + 1e-6)


# --- 3. priorities, infeasibility, failures, crossed bounds -----------------------------------


@pytest.mark.parametrize("seed", range(20))
def test_a_lower_level_never_degrades_a_higher_one(seed):
    rng = np.random.default_rng(100 + seed)
    n = 5
    A_high, b_high = rng.standard_normal((4, n)), rng.standard_normal(4)
    high = Level(A_high, b_high - 1, b_high, "high")
    low = Level.equality(rng.standard_normal((4, n)), 10 * rng.standard_normal(4), "low")
    alone = HierarchicalQP(n).solve([high])
    paired = HierarchicalQP(n).solve([high, low])
    assert paired.ok
    # Up to the +-tolerance relaxation of the fixed rows, and never by letting `low` in.
    assert paired.violations[0] <= alone.violations[0] + 2 * np.sqrt(4) * DEFAULTS.tolerance
    assert paired.violations[1] > 1.0  # `low` is genuinely in conflict, so this tested something


def test_a_looser_box_below_never_loosens_a_box_above():
    n = 3
    levels = [
        Level.box(n, -1.0, 1.0, "joint limits"),
        Level.box(n, -5.0, 5.0, "looser"),
        Level.box(n, -0.5, 5.0, "one joint", index=np.array([1])),
        Level.equality(np.eye(n), [3.0, -3.0, -3.0], "far target"),
    ]
    solution = HierarchicalQP(n).solve(levels)
    np.testing.assert_allclose(solution.qdot, [1.0, -0.5, -1.0], atol=3e-6)
    assert solution.level_status[:3] == [LevelStatus.MET] * 3


def test_an_infeasible_level_degrades_only_itself_and_below():
    n = 3
    box = Level.box(n, -1.0, 1.0, "box")
    # qd0 >= 0.5 and qd0 <= -0.5 at once: no qd meets this level.
    contradiction = Level(
        np.array([[1.0, 0, 0], [1.0, 0, 0]]), [0.5, -np.inf], [np.inf, -0.5], "contradiction"
    )
    other_joints = Level.equality(np.array([[0, 1.0, 0], [0, 0, 1.0]]), [0.3, -0.2], "others")
    solution = HierarchicalQP(n).solve([box, contradiction, other_joints])
    assert solution.ok and solution.status is HQPStatus.RELAXED and solution.relaxed
    assert solution.level_status == [LevelStatus.MET, LevelStatus.RELAXED, LevelStatus.MET]
    assert solution.violations[0] == 0.0
    np.testing.assert_allclose(solution.violations[1], np.sqrt(0.5), rtol=1e-5)  # qd0 = 0
    np.testing.assert_allclose(solution.qdot, [0.0, 0.3, -0.2], atol=1e-5)


def test_a_level_that_cannot_be_met_at_all_gives_a_finite_relaxed_command():
    level = Level.equality(np.array([[1.0, 0.0], [1.0, 0.0]]), [1.0, 2.0], "qd0 = 1 and 2")
    solution = HierarchicalQP(2).solve([level])
    assert solution.ok and np.isfinite(solution.qdot).all()
    assert solution.status is HQPStatus.RELAXED
    assert solution.level_status == [LevelStatus.RELAXED]
    np.testing.assert_allclose(solution.qdot, [1.5, 0.0], atol=1e-5)
    np.testing.assert_allclose(solution.slacks[0], [-0.5, 0.5], atol=1e-5)


def assert_safe_failure(solution, level_name):
    assert not solution.ok and solution.status is HQPStatus.SOLVER_FAILURE
    np.testing.assert_array_equal(solution.qdot, 0.0)
    assert all(np.isfinite(w).all() for w in solution.slacks)
    assert np.isfinite(solution.violations).all()
    assert LevelStatus.FAILED in solution.level_status
    assert level_name in solution.message


class FailingModel:
    """Stands in for daqp.Model: sets up fine, never solves."""

    settings: dict = {}

    def setup(self, *args, **kwargs):
        return 1, 0.0

    def update(self, **kwargs):
        return 0

    def solve(self):
        return np.full(3, np.nan), np.nan, -1, {}


class FailingDaqp:
    """Stands in for the daqp module: every solve reports infeasible."""

    Model = FailingModel

    @staticmethod
    def solve(H, *args, **kwargs):
        return np.full(H.shape[0], np.nan), np.nan, -1, {}


def test_a_solver_failure_gives_zero_velocity_never_nan(monkeypatch):
    monkeypatch.setattr(solver_module, "daqp", FailingDaqp)
    monkeypatch.setattr(
        solver_module._ClarabelBackend, "solve_level", lambda *args: (None, "injected failure")
    )
    levels = [Level.box(3, -1.0, 1.0, "box"), Level.equality(np.ones((1, 3)), [5.0], "sum")]
    solution = HierarchicalQP(3).solve(levels)
    assert_safe_failure(solution, "sum")
    assert solution.level_status == [LevelStatus.MET, LevelStatus.FAILED]
    np.testing.assert_allclose(solution.slacks[1], [5.0])  # what the zero command leaves undone


def test_a_failed_warm_solve_is_retried_from_scratch(monkeypatch):
    real_model = solver_module.daqp.Model

    class FlakyModel:
        """A real daqp model whose warm solves (after update) report an iteration limit."""

        def __init__(self):
            self._model, self._warm = real_model(), False

        def setup(self, *args, **kwargs):
            self._warm = False
            return self._model.setup(*args, **kwargs)

        def update(self, **kwargs):
            self._warm = True
            return self._model.update(**kwargs)

        def solve(self):
            x, fval, exitflag, info = self._model.solve()
            return (
                (np.full_like(x, 123.0), fval, -4, info)
                if self._warm
                else (x, fval, exitflag, info)
            )

        def __getattr__(self, name):
            return getattr(self._model, name)

        def __setattr__(self, name, value):
            if name in ("_model", "_warm"):
                object.__setattr__(self, name, value)
            else:
                setattr(self._model, name, value)

    levels = paper_cascade(5)
    expected = HierarchicalQP(18).solve(levels).qdot
    monkeypatch.setattr(solver_module.daqp, "Model", FlakyModel)
    solver = HierarchicalQP(18)
    solver.solve(levels)
    setups = solver.solver_setups
    solution = solver.solve(levels)
    assert solution.ok
    np.testing.assert_allclose(solution.qdot, expected, atol=1e-6)
    assert solver.solver_setups == 2 * setups  # every daqp level was set up again


def test_nan_smuggled_into_a_level_gives_zero_velocity_never_nan():
    level = Level.equality(np.array([[1.0, 2.0], [0.0, 1.0]]), [1.0, 1.0], "task")
    level.A[0, 0] = np.nan  # after validation, as a buggy caller reusing its buffer would
    assert_safe_failure(HierarchicalQP(2).solve([level]), "task")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.ones(3), np.zeros(3), np.ones(3)), "2-D"),
        ((np.ones((3, 2)), np.zeros(2), np.ones(3)), "shape"),
        ((np.ones((2, 2)), [0.0, np.nan], [1.0, 1.0]), "NaN"),
        ((np.array([[1.0, np.nan]]), [0.0], [1.0]), "NaN"),
        ((np.ones((1, 2)), [np.inf], [np.inf]), "inf"),
    ],
)
@pytest.mark.filterwarnings("ignore:invalid value encountered")  # inf - inf while validating
def test_bad_levels_are_rejected_naming_the_level(args, match):
    with pytest.raises(ValueError, match=match) as error:
        Level(*args, name="wrist")
    assert "wrist" in str(error.value)


def test_a_level_with_the_wrong_width_is_rejected():
    with pytest.raises(ValueError, match="'arm'.*3 columns"):
        HierarchicalQP(2).solve([Level.box(3, -1.0, 1.0, "arm")])


@pytest.mark.parametrize(
    ("policy", "expected"),
    [("nearest_zero", [1.95, -1.95, 0.0]), ("midpoint", [2.475, -2.475, 0.5])],
)
def test_crossed_bounds_are_clamped_and_reported(policy, expected):
    # Joint 0 is past its lower limit: the CBF bound asks for 3 rad/s, the velocity limit allows
    # 1.95 rad/s; joint 1 the mirror image; joint 2 has bounds crossed across zero.
    lower, upper = np.array([3.0, -1.95, 1.5, 0.0]), np.array([1.95, -3.0, -0.5, 1.0])
    # As a box (closed form) and as general rows 2 qd <= 2 b (daqp path).
    for levels in (
        [Level.box(4, lower, upper, "limits")],
        [Level(2 * np.eye(4), 2 * lower, 2 * upper, "limits")],
    ):
        solution = HierarchicalQP(4, crossed_bounds=policy).solve(levels)
        assert solution.ok and solution.clamped
        assert solution.status is HQPStatus.CLAMPED_BOUNDS
        np.testing.assert_array_equal(solution.clamped_rows[0], [0, 1, 2])
        np.testing.assert_allclose(solution.qdot, expected + [0.0], atol=1e-5)
        assert solution.level_status == [LevelStatus.MET]  # the clamped rows are then met


def test_box_closed_form_is_the_level_optimum():
    # A damping as large as the slack weight makes every term of the closed form matter.
    rng = np.random.default_rng(3)
    n = 6
    outer = Level.box(n, -rng.uniform(0.1, 2, n), rng.uniform(0.1, 2, n), "outer")
    lower = rng.uniform(-3, 1, n)
    inner = Level.box(
        n, lower, lower + rng.uniform(0, 1, n), "inner", slack_weight=rng.uniform(0.2, 5, n)
    )
    partial = Level.box(n, 0.7, 0.9, "partial", index=np.array([4, 1]))
    for levels in ([inner], [outer, inner], [outer, partial]):
        closed = HierarchicalQP(n, damping=0.5).solve(levels)
        general = HierarchicalQP(n, damping=0.5, backend="drake_clarabel").solve(levels)
        np.testing.assert_allclose(closed.qdot, general.qdot, atol=1e-6)


def test_slack_weights_split_an_unmeetable_level():
    # (x - 1)^2 + 3 (x - 2)^2 is least at x = 1.75.
    level = Level.equality(np.array([[1.0], [1.0]]), [1.0, 2.0], "split", slack_weight=[1, 3])
    for backend in ("daqp", "drake_clarabel"):
        solution = HierarchicalQP(1, backend=backend).solve([level])
        np.testing.assert_allclose(solution.qdot, [1.75], atol=1e-5)


# --- 4. the two backends agree ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "n", "seed"),
    [(mixed_hierarchy, 6, s) for s in range(4)] + [(paper_cascade, 18, s) for s in range(4)],
)
def test_backends_agree(make, n, seed):
    levels = make(seed)
    fast = HierarchicalQP(n).solve(levels)
    cross = HierarchicalQP(n, backend="drake_clarabel").solve(levels)
    assert fast.ok and cross.ok
    assert fast.status is cross.status
    scale = 1 + np.abs(cross.qdot).max()
    np.testing.assert_allclose(fast.qdot, cross.qdot, atol=1e-4 * scale)
    np.testing.assert_allclose(fast.violations, cross.violations, rtol=1e-4, atol=1e-5)


# --- 5. a single weighted QP breaks the priority the HQP keeps --------------------------------


def test_weighted_single_qp_violates_a_priority_the_hqp_keeps():
    # 2-DOF: high priority qd0 <= 0.1 (a joint velocity bound), low priority qd = (5, 0) strongly.
    bound = Level(np.array([[1.0, 0.0]]), [-np.inf], [0.1], "bound")
    target = Level.equality(np.eye(2), [5.0, 0.0], "target")
    # pink/mink/DiffIK style: min 1 * (qd0 - 0.1)_+^2 + 1e-3 ||qd - (5, 0)||^2. With the hinge
    # active this is the least-squares problem below.
    rows = np.vstack([[1.0, 0.0], np.sqrt(1e-3) * np.eye(2)])
    weighted, *_ = np.linalg.lstsq(
        rows, np.r_[0.1, np.sqrt(1e-3) * np.array([5.0, 0.0])], rcond=None
    )
    assert weighted[0] > 0.1 + 4e-3  # the hinge is indeed active: the bound is broken
    solution = HierarchicalQP(2).solve([bound, target])
    assert solution.violations[0] <= DEFAULTS.tolerance
    np.testing.assert_allclose(solution.qdot, [0.1, 0.0], atol=2e-6)
    # Strict: no weight on the lower level can buy it any of the bound.
    heavy = Level.equality(np.eye(2), [5.0, 0.0], "target", slack_weight=1e6)
    assert HierarchicalQP(2).solve([bound, heavy]).violations[0] <= DEFAULTS.tolerance


# --- reuse across ticks -----------------------------------------------------------------------


def test_a_warm_started_solver_matches_a_fresh_one_tick_by_tick():
    rng = np.random.default_rng(7)
    persistent = HierarchicalQP(18)
    for tick in range(40):
        levels = paper_cascade(3)
        t = 0.02 * tick
        # Slowly varying data, and a change of the number of wall rows halfway.
        walls = levels[1].A * (1 + 0.05 * np.sin(t)) if tick < 20 else levels[1].A[:40]
        levels[1] = Level(
            walls,
            np.full(walls.shape[0], -np.inf),
            levels[1].upper[: walls.shape[0]] + 0.1 * np.sin(3 * t),
            "walls",
        )
        levels[2] = Level.equality(levels[2].A, levels[2].lower + np.sin(t + rng.random()), "adm")
        warm, cold = persistent.solve(levels), HierarchicalQP(18).solve(levels)
        assert warm.ok and cold.ok
        np.testing.assert_allclose(warm.qdot, cold.qdot, atol=1e-6)
    assert persistent.solver_setups < 3 * 6  # models were reused, not rebuilt every tick


def test_trivial_hierarchies():
    solution = HierarchicalQP(3).solve([])
    assert solution.ok and solution.status is HQPStatus.OPTIMAL
    np.testing.assert_array_equal(solution.qdot, 0.0)
    empty = Level(np.zeros((0, 3)), np.zeros(0), np.zeros(0), "empty")
    solution = HierarchicalQP(3).solve([empty, Level.equality(np.eye(3), [1.0, 2.0, 3.0])])
    assert solution.ok and solution.level_status == [LevelStatus.MET, LevelStatus.MET]
    np.testing.assert_allclose(solution.qdot, [1, 2, 3], rtol=1e-5)


def test_repeated_box_rows_go_through_the_general_path_and_agree():
    # The CBF and velocity rows of each joint kept apart (index repeats) vs merged by hand.
    n = 4
    cbf_lower, cbf_upper = np.array([-0.5, 0.2, -3, -1]), np.array([0.5, 1.0, 3, -0.4])
    velocity = np.full(n, 0.8)
    separate = Level.box(
        n,
        np.r_[cbf_lower, -velocity],
        np.r_[cbf_upper, velocity],
        "limits",
        index=np.r_[np.arange(n), np.arange(n)],
    )
    merged = Level.box(n, np.maximum(cbf_lower, -velocity), np.minimum(cbf_upper, velocity))
    assert separate.box_index is not None and not separate.box_unique and merged.box_identity
    task = Level.equality(np.ones((1, n)), [10.0], "sum")
    a, b = HierarchicalQP(n).solve([separate, task]), HierarchicalQP(n).solve([merged, task])
    np.testing.assert_allclose(a.qdot, b.qdot, atol=1e-5)
    np.testing.assert_allclose(a.qdot, [0.5, 0.8, 0.8, -0.4], atol=1e-5)


def test_degenerate_random_hierarchies_never_fail():
    # Deliberately degenerate stacks (more active fixed rows than joints) on which daqp alone
    # calls some feasible levels infeasible; the listed seeds needed each kind of fallback with
    # daqp 0.11. The fallbacks must absorb every one of them.
    cases = [(mixed_hierarchy, 6, seed) for seed in [*range(100), 360, 478, 513, 1551, 1888]]
    cases += [(paper_cascade, 18, seed) for seed in [*range(50), 18, 108, 125]]
    fallbacks = 0
    for make, n, seed in cases:
        solver = HierarchicalQP(n)
        solution = solver.solve(make(seed))
        assert solution.ok, (make.__name__, seed, solution.message)
        fallbacks += solver.solver_fallbacks
    assert fallbacks > 0  # the fallback chain was exercised


def test_a_level_daqp_cannot_solve_is_solved_by_clarabel(monkeypatch):
    levels = mixed_hierarchy(2)
    expected = HierarchicalQP(6, backend="drake_clarabel").solve(levels)
    monkeypatch.setattr(solver_module, "daqp", FailingDaqp)
    solution = HierarchicalQP(6).solve(levels)
    assert solution.ok and "solved by Clarabel" in solution.message
    np.testing.assert_allclose(solution.qdot, expected.qdot, atol=1e-7)


def test_level_structure_matches_a_direct_reading():
    """The kernels that read a level's structure agree with numpy on selection rows (box),
    equality counts and bad bounds, for any memory layout of A."""
    eye = np.eye(4)
    cases = {
        "identity": (eye.copy(), (True, True, [0, 1, 2, 3])),
        "permutation": (eye[[2, 0, 3, 1]].copy(), (False, True, [2, 0, 3, 1])),
        "repeated joint": (eye[[0, 2, 2]].copy(), (False, False, [0, 2, 2])),
        "fortran order": (np.asfortranarray(eye[[1, 3]]), (False, True, [1, 3])),
        "column view": (np.eye(5)[:, :4][[3, 0]], (False, True, [3, 0])),
        "minus one": (-eye[:2], None),
        "a two": (2 * eye[:2], None),
        "two entries": (eye[:2] + eye[[1, 2]], None),
        "zero row": (np.vstack([eye[0], np.zeros(4)]), None),
    }
    for name, (A, expected) in cases.items():
        level = Level(A, np.zeros(len(A)), np.ones(len(A)), name)
        if expected is None:
            assert level.box_index is None and not level.box_unique, name
        else:
            identity, unique, index = expected
            np.testing.assert_array_equal(level.box_index, index, err_msg=name)
            assert (level.box_identity, level.box_unique) == (identity, unique), name
    lower, upper = np.array([0.0, 1.0, -np.inf, 2.0]), np.array([0.0, 3.0, 0.0, 2.0])
    level = Level(np.ones((4, 3)), lower, upper)
    assert level.n_equalities == 2 and not level.has_crossed_bounds
    assert Level(np.ones((2, 3)), [1.0, 0.0], [0.5, 1.0]).has_crossed_bounds
    for lo, up in (([0.0, np.nan], [1.0, 1.0]), ([np.inf, 0.0], [np.inf, 1.0]), ([0.0], [-np.inf])):
        with pytest.raises(ValueError):
            Level(np.ones((len(lo), 3)), lo, up)
    with pytest.raises(ValueError, match="A contains"):
        Level(np.full((2, 3), np.inf)[:, ::2], [0.0, 0.0], [1.0, 1.0])


# --- 6. no daqp soft mode; no backend output used unchecked ------------------------------------

DATA = Path(__file__).parent / "data"

# Run in a subprocess, so that a native abort fails the test instead of killing pytest. Feeds the
# QP that made daqp 0.11's soft-constraint mode corrupt the heap and abort (captured from the old
# every-row-soft fallback: 83 fixed rows, then an 18-row posture level weighted 1e6 and 1) through
# the backend's own level solve, as equalities and as +-0.01 bands (the hard-then-slack path),
# then a few cascades through HierarchicalQP, all with daqp behind a recorder.
SOFT_MODE_SCRIPT = """
import sys
import numpy as np
import daqp
from pydrake.solvers import ClarabelSolver, MathematicalProgram
from canopies_drake.hqp import HierarchicalQP, Level
from canopies_drake.hqp import solver as S

asked, senses = [], []

class RecordingModel:
    # daqp.Model (a Cython class) wrapped: records every attribute asked for and every sense.
    def __init__(self):
        object.__setattr__(self, "_model", daqp.Model())

    def __getattr__(self, name):
        asked.append(name)
        attr = getattr(self._model, name)
        if name not in ("setup", "update"):
            return attr

        def call(*args, **kwargs):
            sense = args[5] if len(args) > 5 else kwargs.get("sense")
            if sense is not None:
                senses.append(np.array(sense))
            return attr(*args, **kwargs)

        return call

    def __setattr__(self, name, value):
        asked.append(name)
        setattr(self._model, name, value)

class RecordingDaqp:
    def __getattr__(self, name):
        asked.append("daqp." + name)
        return RecordingModel if name == "Model" else getattr(daqp, name)

S.daqp = RecordingDaqp()

d = np.load(sys.argv[1])
n, nf = int(d["n"]), int(d["n_fixed"])
A, lo, up, w = d["A"], d["lo"], d["up"], d["w"]
# The level above's command: any point of the fixed rows (the solver contains it when it
# starts cold, so it must lie inside them).
prog = MathematicalProgram()
q = prog.NewContinuousVariables(n)
prog.AddBoundingBoxConstraint(lo[:n], up[:n], q)
prog.AddLinearConstraint(A[:nf], lo[n : n + nf], up[n : n + nf], q)
prog.AddQuadraticCost(np.eye(n), np.zeros(n), q, is_convex=True)
qd_above = ClarabelSolver().Solve(prog).GetSolution(q)

def excess(qd):
    # Beyond 1e-5 (10x the fixed-row relaxation), times the row norm for a row, as documented.
    v = A[:nf] @ qd
    rows = np.maximum(lo[n : n + nf] - v, v - up[n : n + nf])
    rows -= 1e-5 * np.maximum(1.0, np.linalg.norm(A[:nf], axis=1))
    return max(np.max(np.maximum(lo[:n] - qd, qd - up[:n])) - 1e-5, rows.max())

b = lo[n + nf :]
assert np.array_equal(b, up[n + nf :])  # the level is all equalities
for lower, upper in ((b, b), (b - 0.01, b + 0.01)):
    stack = S._Stack(n, A.shape[0])
    stack.A[:nf] = A[:nf]
    stack.lower[: n + nf], stack.upper[: n + nf] = lo[: n + nf], up[: n + nf]
    stack.sense[: n + nf] = d["sense"][: n + nf]
    stack.rows = nf
    level = Level(A[nf:], lower, upper, "posture", slack_weight=w)
    backend = S._DaqpBackend(n, float(d["damping"]), 10 * float(d["primal_tol"]))
    qd, note = backend.solve_level(
        3, stack, level, level.lower, level.upper, level.n_equalities, qd_above
    )
    assert qd is not None and np.isfinite(qd).all(), note
    assert excess(qd) <= 0.0, (excess(qd), note)
    print("level solved:", note or "hard rows")

# Whole cascades, warm over ticks, with an unmeetable wall level (slack models) underneath.
rng = np.random.default_rng(0)
solver = HierarchicalQP(n)
walls = rng.standard_normal((40, n))
for tick in range(5):
    levels = [
        Level.box(n, -1.95, 1.95, "limits"),
        Level(walls, np.full(40, -np.inf), rng.uniform(-3, 0.5, 40), "walls"),
        Level.equality(rng.standard_normal((12, n)), rng.standard_normal(12), "admittance"),
        Level.equality(np.eye(n), rng.standard_normal(n), "posture", slack_weight=w),
    ]
    assert solver.solve(levels).ok

assert "soft_weights" not in asked, "the solver asked daqp for its soft-constraint mode"
assert senses and all(set(np.unique(s)) <= {0, 5} for s in senses), "a sense other than 0, 5"
assert {"setup", "update", "solve"} <= set(asked), sorted(set(asked))  # the recorder saw it all
print("OK")
"""


def test_the_qp_that_aborted_daqp_soft_mode_is_solved_without_it():
    result = subprocess.run(
        [sys.executable, "-c", SOFT_MODE_SCRIPT, str(DATA / "daqp_soft_call_abort.npz")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, (result.returncode, result.stdout, result.stderr[-3000:])
    assert result.stdout.strip().endswith("OK"), result.stdout


def test_the_solver_code_never_names_daqp_soft_weights():
    # Names, attributes and strings (a getattr) of the code; prose in docstrings does not count.
    names = set()
    for node in ast.walk(ast.parse(inspect.getsource(solver_module))):
        if isinstance(node, ast.Attribute):
            names.add(node.attr)
        elif isinstance(node, ast.Name):
            names.add(node.id)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            names.add(node.value)
    assert "daqp" in names and "soft_weights" not in names


def corrupting_daqp(corrupt, primary_only: bool = True, n: int = 6):
    """A stand-in for the daqp module: real models, except that each solve over ``qd`` alone
    (the primary, hard formulation: ``n`` variables) reports success with
    ``corrupt(x, upper_bounds)`` instead; with ``primary_only=False`` every model does."""
    real = solver_module.daqp

    class Model:
        def __init__(self):
            self._model, self._primary, self._upper = real.Model(), False, None

        settings = property(
            lambda self: self._model.settings,
            lambda self, value: setattr(self._model, "settings", value),
        )

        def setup(self, H, f, A, bupper, blower, sense):
            self._primary = H.shape[0] == n or not primary_only
            self._upper = np.array(bupper[: H.shape[0]])
            return self._model.setup(H, f, A, bupper, blower, sense)

        def update(self, **kwargs):
            return self._model.update(**kwargs)

        def solve(self):
            x, fval, exitflag, info = self._model.solve()
            if self._primary:
                return corrupt(x, self._upper), fval, 1, info
            return x, fval, exitflag, info

    class Daqp:
        pass

    Daqp.Model = Model
    return Daqp


def nan_output(x, upper):
    return np.full_like(x, np.nan)


def outside_the_bounds(x, upper):
    """10 rad/s above the simple bounds it was given (above 0 where a joint has none)."""
    return np.where(np.isfinite(upper[: x.size]), upper[: x.size], 0.0) + 10.0


def assert_within_box(solution, box: Level):
    assert np.isfinite(solution.qdot).all()
    assert np.all(solution.qdot >= box.lower - 1e-5) and np.all(solution.qdot <= box.upper + 1e-5)


@pytest.mark.parametrize("corrupt", [nan_output, outside_the_bounds])
def test_a_corrupt_primary_output_is_rejected_and_a_fallback_used(monkeypatch, corrupt):
    levels = mixed_hierarchy(1)
    expected = HierarchicalQP(6).solve(levels)
    monkeypatch.setattr(solver_module, "daqp", corrupting_daqp(corrupt))
    solver = HierarchicalQP(6)
    solution = solver.solve(levels)
    assert solution.ok and solver.solver_rejections > 0
    assert (
        "output rejected" in solution.message and "solved with slack variables" in solution.message
    )
    assert_within_box(solution, levels[0])
    # The slack formulation is the same Eq. (10); it differs only by the damping's trade-off.
    np.testing.assert_allclose(solution.qdot, expected.qdot, atol=1e-4)
    np.testing.assert_allclose(solution.violations, expected.violations, rtol=1e-4, atol=1e-5)


class GarbageClarabel:
    """Stands in for Drake's ClarabelSolver: claims success, returns NaN."""

    class Result:
        def is_success(self):
            return True

        def GetSolution(self, variables):
            return np.full(len(variables), np.nan)

    def Solve(self, prog):
        return self.Result()


@pytest.mark.parametrize("corrupt", [nan_output, outside_the_bounds])
def test_when_every_backend_output_is_corrupt_the_command_is_zero(monkeypatch, corrupt):
    levels = mixed_hierarchy(1)
    monkeypatch.setattr(solver_module, "daqp", corrupting_daqp(corrupt, primary_only=False))
    solver = HierarchicalQP(6)
    monkeypatch.setattr(solver._backend._last_resort, "_solver", GarbageClarabel())
    solution = solver.solve(levels)
    assert_safe_failure(solution, "walls")  # level 0 is the closed-form box, not daqp
    assert "output rejected" in solution.message and "Clarabel: output rejected" in solution.message
    assert solver.solver_rejections >= 4  # hard, slack, proximal, Clarabel


def test_an_exception_inside_daqp_gives_a_fallback_result(monkeypatch):
    levels = mixed_hierarchy(1)
    expected = HierarchicalQP(6).solve(levels)

    def raising(x, upper):
        raise RuntimeError("injected daqp error")

    monkeypatch.setattr(solver_module, "daqp", corrupting_daqp(raising))
    solution = HierarchicalQP(6).solve(levels)
    assert solution.ok and "daqp raised" in solution.message
    np.testing.assert_allclose(solution.qdot, expected.qdot, atol=1e-4)

    monkeypatch.setattr(solver_module, "daqp", corrupting_daqp(raising, primary_only=False))
    solution = HierarchicalQP(6).solve(levels)
    assert solution.ok and "solved by Clarabel" in solution.message
    np.testing.assert_allclose(solution.qdot, expected.qdot, atol=1e-4)


# pydrake turns a failed Drake assertion into SystemExit.
@pytest.mark.parametrize("error", [RuntimeError("injected"), SystemExit("a Drake assertion")])
def test_an_exception_everywhere_gives_zero_velocity_not_an_exception(monkeypatch, error):
    def daqp_raises(*args):
        raise RuntimeError("injected daqp error")

    class RaisingClarabel:
        def Solve(self, prog):
            raise error

    monkeypatch.setattr(solver_module, "daqp", corrupting_daqp(daqp_raises, primary_only=False))
    solver = HierarchicalQP(6)
    monkeypatch.setattr(solver._backend._last_resort, "_solver", RaisingClarabel())
    solution = solver.solve(mixed_hierarchy(1))
    assert_safe_failure(solution, "walls")
    assert "daqp raised" in solution.message and "Clarabel raised" in solution.message


def test_a_level_of_equalities_and_inequalities_gets_its_eq10_optimum():
    # qd0 = 1 and qd0 <= 0 in one level: Eq. (10) splits the difference, (q - 1)^2 + q^2 is
    # least at 0.5; meeting the inequality hard would give 0. Likewise with weights 1 and 3.
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    for weight, expected in ((1.0, 0.5), (np.array([1.0, 3.0]), 0.25)):
        level = Level(A, [1.0, -np.inf], [1.0, 0.0], "mixed", slack_weight=weight)
        for backend in ("daqp", "drake_clarabel"):
            solution = HierarchicalQP(2, backend=backend).solve([level])
            np.testing.assert_allclose(solution.qdot, [expected, 0.0], atol=1e-5)


def adversarial_cascade(seed: int, n: int = 18):
    """The paper's shape made hostile: joints at and past their limits (bounds that meet), 90
    safety rows (60 walls and CBF rows of norm 1 to 1000, some beyond reach of the box, and 15
    pairs that contradict each other), 12 admittance rows of norm up to 1000, a posture task
    weighted 1e6 on two joints on every third seed."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2.1, 2.1, n)
    lower, upper = np.maximum(-10 * (q + 2), -1.95), np.minimum(10 * (2 - q), 1.95)
    upper = np.maximum(upper, lower)
    walls = rng.standard_normal((60, n))
    walls *= 10.0 ** rng.uniform(0, 3, (60, 1)) / np.linalg.norm(walls, axis=1, keepdims=True)
    wall_bound = np.abs(walls).sum(axis=1) * rng.uniform(-0.3, 0.6, 60)
    pairs, centre = rng.standard_normal((15, n)), rng.uniform(-1, 1, 15)
    safety = Level(
        np.vstack([walls, pairs, pairs]),
        np.r_[np.full(60, -np.inf), centre, np.full(15, -np.inf)],
        np.r_[wall_bound, np.full(15, np.inf), centre - rng.uniform(0, 0.5, 15)],
        "safety",
    )
    jacobian = rng.standard_normal((12, n)) * 10.0 ** rng.uniform(0, 3, (12, 1))
    weight = np.r_[1e6, 1e6, np.ones(n - 2)] if seed % 3 == 0 else 1.0
    return [
        Level.box(n, lower, upper, "limits"),
        safety,
        Level.equality(jacobian, 50 * rng.standard_normal(12), "admittance"),
        Level.equality(np.eye(n), rng.standard_normal(n), "posture", slack_weight=weight),
    ]


def test_adversarial_paper_shaped_hierarchies_stay_safe():
    unmet = 0
    for seed in range(300):
        levels = adversarial_cascade(seed)
        solution = HierarchicalQP(18).solve(levels)
        assert solution.ok, (seed, solution.message)
        assert_within_box(solution, levels[0])
        reference = lexicographic_reference(levels[:2])
        # The safety level is no worse than its exact lexicographic optimum allows.
        assert solution.violations[1] <= reference[1] * (1 + 1e-4) + 1e-5, seed
        unmet += reference[1] > 1e-3
    assert unmet > 100  # the safety level was often genuinely unmeetable


def test_a_level_cost_is_its_own_joint_regularisation_and_binds_no_level_below():
    """Level.cost adds diag(cost) to the level's Q_i: the level's optimum is the weighted
    least squares (Q + 2 A^T W A) q = 2 A^T W b, on every back-end, and a level below may
    still move the joints the cost made expensive (only the slack is fixed)."""
    rng = np.random.default_rng(4)
    A, b = rng.standard_normal((3, 6)), rng.standard_normal(3)
    cost = np.array([0.0, 0.0, 5.0, 5.0, 0.0, 50.0])
    level = Level(A, b, b, "damped", 1.0, cost)
    Q = DEFAULTS.damping * np.eye(6) + np.diag(cost)
    expected = np.linalg.solve(Q + 2 * A.T @ A, 2 * A.T @ b)
    for backend in ("daqp", "drake_clarabel"):
        solution = HierarchicalQP(6, backend=backend).solve([level])
        np.testing.assert_allclose(solution.qdot, expected, atol=1e-5)
    # Below it, a task on the penalised joint 5, in the null space left by the level's rows.
    below = Level.equality(np.eye(6)[[5]], [0.7], "joint 5")
    solution = HierarchicalQP(6).solve([level, below])
    fixed = A @ solution.qdot
    np.testing.assert_allclose(fixed, A @ expected, atol=1e-5)  # the level keeps its slack
    assert abs(solution.qdot[5] - 0.7) < abs(expected[5] - 0.7)  # and joint 5 moved toward 0.7
    with pytest.raises(ValueError, match="cost"):
        Level(A, b, b, "bad", 1.0, -cost)
    with pytest.raises(ValueError, match="cost"):
        Level(A, b, b, "bad", 1.0, np.full(6, np.nan))


def test_a_level_without_finite_bounds_is_skipped_and_binds_nothing():
    rng = np.random.default_rng(5)
    free = Level(rng.standard_normal((4, 5)), np.full(4, -np.inf), np.full(4, np.inf), "free")
    assert free.unbounded
    task = Level.equality(rng.standard_normal((3, 5)), rng.standard_normal(3), "task")
    with_free = HierarchicalQP(5).solve([free, task])
    without = HierarchicalQP(5).solve([task])
    np.testing.assert_array_equal(with_free.qdot, without.qdot)
    assert with_free.level_status[0] is LevelStatus.MET and with_free.violations[0] == 0.0
    one_sided = Level(np.eye(2), [-np.inf, -np.inf], [np.inf, 1.0], "one bound")
    assert not one_sided.unbounded
