"""Hierarchies from YAML: the paper's Figures 4, 8, 10, 11; bad files fail clearly."""

import pytest

from canopies_drake.config import CONFIGS_DIR, ConfigError
from canopies_drake.controller_config import load_controller_config
from canopies_drake.hqp.hierarchy import build_hierarchy, load_hierarchy_config
from canopies_drake.hqp.tasks import TaskInputs
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions

# Every hierarchy with a tool the operator may guide caps the guided tools' speed right under
# the joint limits (not in the paper; hqp/limits.py).
TOP = [["joint_limits"], ["tool_speed_limit"]]
SAFETY = ["self_collisions", "virtual_walls"]
FIGURES = {
    "figure4_safety": [["joint_limits"], SAFETY, ["posture"]],
    "figure8_hand_guiding": [*TOP, SAFETY, ["hand_guiding"]],
    "figure10_admittance": [*TOP, SAFETY, ["admittance"]],
    "figure11_admittance_posture": [*TOP, SAFETY, ["admittance"], ["posture"]],
}


@pytest.fixture(scope="module")
def setup():
    robot = load_robot_config()
    return robot, load_controller_config(), RobotKinematics(robot), home_positions(robot)


def test_every_hierarchy_file_is_a_paper_figure():
    assert {p.stem for p in (CONFIGS_DIR / "hierarchies").glob("*.yaml")} == set(FIGURES)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_figure_hierarchies_build_with_their_levels(setup, name):
    robot, controller, kin, home = setup
    h = build_hierarchy(load_hierarchy_config(name), robot, controller, kin.point_names, home[3:])
    assert [[t.name for t in level] for level in h.tasks] == FIGURES[name]
    state = kin.compute(home)
    from canopies_drake.hqp.tasks import EndEffectorReference
    from canopies_drake.spatial import rotation_to_quaternion

    refs = {
        s: EndEffectorReference(
            state.frames[f"{s}_tcp"].p_W, rotation_to_quaternion(state.frames[f"{s}_tcp"].R_W)
        )
        for s in ("left", "right")
    }
    levels = h.levels(state, TaskInputs(references=refs))
    assert all(level.A.shape[1] == 18 for level in levels)
    # 18 joint rows + 10 wall rows + 61 collision rows: at least the paper's 86 CBF rows, and
    # 13 speed-cap rows per tool that may be guided.
    rows = {level.name: level.A.shape[0] for level in levels}
    assert rows["joint_limits"] + rows["safety"] == 89
    assert rows.get("speed_limit", 26) == 26


def _write(tmp_path, text):
    path = tmp_path / "h.yaml"
    path.write_text(text)
    return str(path)


def test_unknown_task_name_is_a_clear_error(tmp_path):
    path = _write(tmp_path, "levels:\n  - name: a\n    tasks: [{task: joint_limit}]\n")
    with pytest.raises(ConfigError, match=r"h\.yaml: .*unknown task 'joint_limit' \(known: "):
        load_hierarchy_config(path)


def test_wrong_dimensions_are_a_clear_error(tmp_path):
    path = _write(tmp_path, "levels:\n  - name: a\n    tasks: [{task: posture, gain: [1, 2]}]\n")
    with pytest.raises(ConfigError, match=r"posture\.gain: expected 16 gains .* got 2"):
        load_hierarchy_config(path)
    path = _write(tmp_path, "levels:\n  - name: a\n    tasks: [{task: admittance, sides: [up]}]\n")
    with pytest.raises(ConfigError, match=r"admittance\.sides: unknown side 'up'"):
        load_hierarchy_config(path)
    path = _write(tmp_path, "levels:\n  - name: a\n    tasks: []\n")
    with pytest.raises(ConfigError, match=r"a\.tasks: a level needs at least one task"):
        load_hierarchy_config(path)
