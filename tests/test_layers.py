"""The package's layers import only downward (README, "Layout"): every ``canopies_drake``
import of every module, read from its source, goes to a module of the same or a lower layer,
and the two siblings of layer 2, ``systems`` and ``station``, do not import each other."""

import ast
from pathlib import Path

import pytest

from canopies_drake.config import REPO_ROOT

PACKAGE = REPO_ROOT / "canopies_drake"

#: Layer of each module (by dotted name under canopies_drake; a package's modules share its
#: entry unless listed themselves).
LAYERS = {
    # 0: the ground floor: joint order, typed configs, robot model, spatial math, geometry.
    "joint_order": 0,
    "config": 0,
    "validation": 0,
    "robot_config": 0,
    "controller_config": 0,
    "station_config": 0,
    "perception_config": 0,
    "experiment_config": 0,
    "scenarios": 0,
    "robot_model": 0,
    "spatial": 0,
    "bunch_geometry": 0,
    "leaf_geometry": 0,
    "safety_geometry": 0,
    # 1: the numeric core (numpy, Drake's plant for poses; no diagram).
    "kinematics": 1,
    "hqp": 1,
    "ft_filter": 1,
    "trajectory": 1,
    "safety_audit": 1,
    # 2: Drake systems and the station, siblings.
    "systems": 2,
    "station": 2,
    # 3: the builder.
    "diagram": 3,
    "ft_calibration": 3,
    "station_rig": 3,
    # 4: runs, their folders, analysis, campaigns.
    "runner": 4,
    "run_summary": 4,
    "run_folder": 4,
    "analysis": 4,
    "campaign": 4,
    # 5: the face.
    "cli": 5,
}
SIBLINGS = {"systems", "station"}


def _layer_key(module: str) -> str:
    parts = module.split(".")
    return parts[0] if parts[0] in LAYERS else module


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module under canopies_drake) of every import in ``path``, at any depth."""
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            if name.startswith("canopies_drake."):
                found.append((node.lineno, name.removeprefix("canopies_drake.")))
    return found


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_has_a_layer():
    missing = []
    for path in MODULES:
        rel = path.relative_to(PACKAGE).with_suffix("")
        if rel.name == "__init__" and len(rel.parts) == 1:
            continue
        key = rel.parts[0]
        if key not in LAYERS:
            missing.append(str(rel))
    assert not missing, f"modules without a layer in tests/test_layers.py: {missing}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_go_only_downward(path):
    rel = path.relative_to(PACKAGE).with_suffix("")
    if rel.parts == ("__init__",):
        return
    own = rel.parts[0]
    wrong = []
    for line, target in _imports(path):
        other = _layer_key(target)
        if other == own:
            continue  # within a package or module
        if LAYERS[other] > LAYERS[own]:
            wrong.append(f"line {line}: {target} (layer {LAYERS[other]} > {LAYERS[own]})")
        elif own in SIBLINGS and other in SIBLINGS:
            wrong.append(f"line {line}: {target} (the sibling of {own})")
    assert not wrong, f"{rel} imports upward: " + "; ".join(wrong)
