"""The bare daqp references of ``bench/hqp_tick.py`` solve the cascade the project solves.

The bench judges the project's cascade against a bare daqp cascade on the same rows; that ratio
means something only if the bare cascade reaches the same command. No timing is asserted.
"""

import importlib.util

import numpy as np

from canopies_drake.config import REPO_ROOT
from canopies_drake.hqp import HierarchicalQP


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "bench" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bare_cascade_reaches_the_projects_command():
    bench, scaling = _load("hqp_tick"), _load("hqp_scaling")
    scene, solver, bare = scaling.PaperCascade(), HierarchicalQP(18), bench.BareCascade(18)
    worst = 0.0
    for tick in range(60):
        levels = scene.levels(*scene.data(tick * scaling.TICK_S))
        solution = solver.solve(levels)
        worst = max(worst, float(np.abs(bare.solve(levels) - solution.qdot).max()))
        assert bench.native_hierarchy(levels, 18) is not None
        scene.advance(solution.qdot)
    assert bare.failures == 0
    assert worst < 1e-3  # rad/s; both damp with 1e-6 and relax fixed rows by 1e-6
