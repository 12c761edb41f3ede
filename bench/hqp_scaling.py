"""Timing of the HQP cascade (canopies_drake.hqp): the paper's shape, then a scaling table.

Run from the repository root: ``PYTHONPATH=. .venv/bin/python bench/hqp_scaling.py``
(about 30 s). Not a test: it prints numbers, it asserts nothing about them.

The paper-shaped cascade (18 joint velocities) is, highest priority first:
  1. joint limits: 36 rows, the joint-position CBF bounds of Eq. (14) and the velocity limits of
     Eq. (15), merged into one 18-row box (max of the lower, min of the upper bounds);
  2. 50 virtual-wall / collision rows ``a_k qd <= b_k``, random but feasible (b_k > 0);
  3. 12 admittance equality rows (two 6-D end-effector tasks);
  4. 18 posture equality rows.
The data varies slowly between ticks (10 ms ticks, joints integrating the command), as in a
control loop, so the daqp models are warm-started from the previous tick.
"""

import time

import numpy as np

from canopies_drake.hqp import HierarchicalQP, Level

N = 18
TICK_S = 0.01
VELOCITY_LIMIT = 1.95  # rad/s, Table 1
CBF_GAIN = 10.0  # Table 2, phi_jp


class PaperCascade:
    """Slowly varying data of the paper-shaped cascade."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.q = rng.uniform(-1.5, 1.5, N)
        self.q_home = rng.uniform(-1.0, 1.0, N)
        self.q_lower, self.q_upper = np.full(N, -2.0), np.full(N, 2.0)
        normals = rng.standard_normal((50, N))
        self.normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        self.normals_rate = 0.1 * rng.standard_normal((50, N))
        self.jacobian = rng.standard_normal((12, N))
        self.jacobian_rate = 0.1 * rng.standard_normal((12, N))
        self.phase = rng.uniform(0, 2 * np.pi, 50)

    def data(self, t: float):
        """This tick's rows: box bounds, walls, margins, admittance Jacobian and twist, posture."""
        cbf_lower = -CBF_GAIN * (self.q - self.q_lower)
        cbf_upper = CBF_GAIN * (self.q_upper - self.q)
        return (
            np.maximum(cbf_lower, -VELOCITY_LIMIT),
            np.minimum(cbf_upper, VELOCITY_LIMIT),
            self.normals + np.sin(0.3 * t) * self.normals_rate,
            0.05 + 0.3 * (1 + np.sin(0.7 * t + self.phase)),
            self.jacobian + np.sin(0.5 * t) * self.jacobian_rate,
            0.5 * np.sin(t + np.arange(12)),
            2.0 * (self.q_home - self.q),
        )

    @staticmethod
    def levels(box_lower, box_upper, walls, margins, jacobian, twist, posture) -> list[Level]:
        return [
            Level.box(N, box_lower, box_upper, "joint limits"),
            Level(walls, np.full(walls.shape[0], -np.inf), margins, "walls"),
            Level.equality(jacobian, twist, "admittance"),
            Level.equality(np.eye(N), posture, "posture"),
        ]

    def advance(self, qdot: np.ndarray) -> None:
        self.q = self.q + TICK_S * qdot


def paper_benchmark(ticks: int = 3000) -> None:
    solver, scene = HierarchicalQP(N), PaperCascade()
    build, solve, levels_s, statuses = [], [], [], {}
    for tick in range(ticks):
        data = scene.data(tick * TICK_S)
        start = time.perf_counter()
        levels = scene.levels(*data)
        built = time.perf_counter()
        solution = solver.solve(levels)
        done = time.perf_counter()
        scene.advance(solution.qdot)
        build.append(built - start)
        solve.append(done - built)
        levels_s.append(solution.level_times_s)
        statuses[solution.status.value] = statuses.get(solution.status.value, 0) + 1
    # The first ticks set the daqp models up; the loop runs warm after that.
    build, solve = np.array(build[10:]) * 1e6, np.array(solve[10:]) * 1e6
    per_level = np.median(np.array(levels_s[10:]), axis=0) * 1e6
    print(
        f"Paper-shaped cascade: {N} joints, rows 18 (36 merged) + 50 + 12 + 18, "
        f"{ticks - 10} warm ticks"
    )
    print(
        f"  solve            median {np.median(solve):7.1f} us   p99 "
        f"{np.percentile(solve, 99):7.1f} us"
    )
    print(
        f"  build + solve    median {np.median(build + solve):7.1f} us   p99 "
        f"{np.percentile(build + solve, 99):7.1f} us   (Level construction included)"
    )
    print(
        "  per level median "
        + ", ".join(
            f"{name} {t:.1f}"
            for name, t in zip(["limits", "walls", "admittance", "posture"], per_level, strict=True)
        )
        + " us"
    )
    print(
        f"  statuses {statuses}; daqp setups {solver.solver_setups}, "
        f"fallback solves {solver.solver_fallbacks}"
    )


def scaling_case(total_rows: int, n_levels: int, ticks: int, seed: int = 1):
    """Joint box first, then ``n_levels - 1`` levels sharing the other rows, alternating
    feasible one-sided inequalities and equality tasks."""
    rng = np.random.default_rng(seed)
    sizes = np.full(n_levels - 1, (total_rows - N) // (n_levels - 1))
    sizes[: (total_rows - N) % (n_levels - 1)] += 1
    matrices = [rng.standard_normal((m, N)) / np.sqrt(N) for m in sizes]
    rates = [0.1 * rng.standard_normal((m, N)) / np.sqrt(N) for m in sizes]
    solver, q = HierarchicalQP(N), rng.uniform(-1.5, 1.5, N)
    times = []
    for tick in range(ticks):
        t = tick * TICK_S
        levels = [
            Level.box(
                N,
                np.maximum(-CBF_GAIN * (q + 2), -VELOCITY_LIMIT),
                np.minimum(CBF_GAIN * (2 - q), VELOCITY_LIMIT),
                "limits",
            )
        ]
        for k, (A0, rate) in enumerate(zip(matrices, rates, strict=True)):
            A, m = A0 + np.sin(0.4 * t + k) * rate, A0.shape[0]
            if k % 2 == 0:
                margins = 0.05 + 0.3 * (1 + np.sin(0.7 * t + np.arange(m)))
                levels.append(Level(A, np.full(m, -np.inf), margins, f"inequalities {k}"))
            else:
                levels.append(Level.equality(A, np.sin(t + np.arange(m)), f"task {k}"))
        start = time.perf_counter()
        solution = solver.solve(levels)
        times.append(time.perf_counter() - start)
        q = q + TICK_S * solution.qdot
    return np.median(times[5:]) * 1e6, solver.solver_fallbacks


def scaling_table(ticks: int = 300) -> None:
    rows_grid, levels_grid = (50, 100, 200, 300, 500), (2, 3, 4, 5, 6)
    print(
        f"\nScaling: median us per solve ({N} joints, {ticks} ticks each; the first level is the"
        " 18-row joint box)"
    )
    print("  rows \\ levels " + "".join(f"{n:>9d}" for n in levels_grid))
    fallbacks = 0
    for rows in rows_grid:
        cells = []
        for n_levels in levels_grid:
            median, extra = scaling_case(rows, n_levels, ticks)
            cells.append(median)
            fallbacks += extra
        print(f"  {rows:>13d} " + "".join(f"{c:9.1f}" for c in cells))
    print(f"  fallback solves over the table: {fallbacks}")


if __name__ == "__main__":
    started = time.perf_counter()
    paper_benchmark()
    scaling_table()
    print(f"\n(total {time.perf_counter() - started:.1f} s)")
