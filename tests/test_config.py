"""Config loading: every YAML in configs/ loads; bad input names the file, the key, the form."""

from pathlib import Path

import pytest

from canopies_drake.config import CONFIGS_DIR, ConfigError, load_typed, to_yaml
from canopies_drake.controller_config import ControllerConfig, load_controller_config
from canopies_drake.robot_config import RobotConfig, load_robot_config
from canopies_drake.scenarios import Scenario, load_scenario, resolve

TABLE1_ARM_LOWER = [-0.73, -1.45, -2.41, -2.30, -2.42, -2.03, -3.48]
TABLE1_ARM_UPPER = [1.44, 1.47, 2.41, 1.49, 2.42, 2.03, 1.28]


@pytest.mark.parametrize("path", sorted((CONFIGS_DIR / "scenarios").glob("*.yaml")), ids=str)
def test_every_scenario_loads_with_its_robot_and_controller(path):
    scenario = load_scenario(str(path))
    robot, controller = resolve(scenario)
    assert len(robot.joints) == 16 and len(controller.posture_gain) == 16


def test_robot_yaml_is_table1():
    robot = load_robot_config()
    assert robot.base.yaw == [-3.14, 3.14]
    assert robot.limit("torso_yaw").position == [-1.60, 3.00]
    assert robot.limit("torso_lift").position == [0.0, 0.30]
    assert robot.limit("torso_yaw").velocity == [-0.7, 0.7]
    assert robot.limit("torso_lift").velocity == [-0.2, 0.2]
    for side in ("left", "right"):
        for i in range(7):
            limit = robot.limit(f"{side}_arm_{i + 1}")
            assert limit.position == [TABLE1_ARM_LOWER[i], TABLE1_ARM_UPPER[i]]
            assert limit.velocity == [-1.95, 1.95]


def test_controller_yaml_is_table2():
    c = load_controller_config()
    assert (c.joint_limit_gain, c.virtual_wall_gain, c.self_collision_gain) == (10, 5, 10)
    assert c.virtual_wall_min_distance == 0.3
    t = c.self_collision_min_distance
    assert (t.arm, t.torso, t.head) == (0.2, 0.35, 0.5)
    assert c.autonomous.mass == [20, 3] and c.autonomous.damping == [253, 27]
    assert c.autonomous.stiffness == [800, 60] and c.guided.stiffness == [0, 0]
    assert c.posture_gain == [2.0, 0.5] + [10.0] * 14


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: no such config file"):
        load_typed(RobotConfig, tmp_path / "nope.yaml")


def test_unknown_key_names_file_and_key(tmp_path):
    path = _write(tmp_path, "period: 0.01\nself_collision_min_distance: {arm: 0.2, elbow: 1}\n")
    with pytest.raises(ConfigError) as e:
        load_typed(ControllerConfig, path)
    assert str(path) in str(e.value)
    assert "self_collision_min_distance.elbow: unknown key" in str(e.value)


def test_wrong_type_names_key_and_expected_form(tmp_path):
    path = _write(tmp_path, "station: {time_step: fast}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: station\.time_step: expected a number"):
        load_typed(Scenario, path)
    path = _write(tmp_path, "posture_gain: 3\n")
    with pytest.raises(ConfigError, match=r"posture_gain: expected a list of a number"):
        load_typed(ControllerConfig, path)


def test_lower_above_upper_names_the_joint(tmp_path):
    text = (
        (CONFIGS_DIR / "robot.yaml")
        .read_text()
        .replace(
            "{name: left_arm_4, position: [-2.30, 1.49]",
            "{name: left_arm_4, position: [1.49, -2.30]",
        )
    )
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_typed(RobotConfig, path)
    message = str(e.value)
    assert (
        str(path) in message
        and "left_arm_4.position: expected [lower, upper] with lower <= upper, got lower 1.49"
        in message
    )


def test_wrong_joint_order_and_bad_home_are_rejected(tmp_path):
    text = (CONFIGS_DIR / "robot.yaml").read_text()
    swapped = (
        text.replace("name: torso_yaw,", "name: TMP,")
        .replace("name: torso_lift,", "name: torso_yaw,")
        .replace("name: TMP,", "name: torso_lift,")
    )
    with pytest.raises(ConfigError, match="joints: expected the joints"):
        load_typed(RobotConfig, _write(tmp_path, swapped))
    with pytest.raises(
        ConfigError, match=r"home\.left_arm_1: expected a position within the limits .* got 2\.0"
    ):
        load_typed(
            RobotConfig, _write(tmp_path, text.replace("left_arm_1: 0.7", "left_arm_1: 2.0"))
        )


def test_invalid_yaml_and_bad_overrides(tmp_path):
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_typed(Scenario, _write(tmp_path, "a: [1, 2\n"))
    with pytest.raises(ConfigError, match=r"station\.time_stp: unknown key"):
        load_scenario("home_pose", ["station.time_stp=0.001"])
    with pytest.raises(ConfigError, match=r"time_step: expected 0 < time_step <= 0.01"):
        load_scenario("home_pose", ["station.time_step=0.5"])
    with pytest.raises(ConfigError, match="unknown scenario 'no_such'"):
        load_scenario("no_such")
    assert load_scenario("home_pose", ["station.time_step=0.001"]).station.time_step == 0.001


def test_set_reads_exponent_floats_as_drakes_loader_does():
    """YAML 1.1 (PyYAML) reads 1e9 as a string; Drake's loader, and so --set, as a number."""
    scenario = load_scenario("home_pose", ["duration=2e-1", "station.time_step=1E-3"])
    assert (scenario.duration, scenario.station.time_step) == (0.2, 0.001)
    assert load_scenario("home_pose", ["recording_fps=+3e1"]).recording_fps == 30.0
    with pytest.raises(
        ConfigError, match=r"duration: expected a positive time .* got 1000000000000.0"
    ):
        load_scenario("home_pose", ["duration=1e12"])


def test_an_override_error_names_the_override_that_caused_it():
    """The file is blamed only for its own errors; among overrides, the one after which the
    error appears (a later override that fixes an earlier one is no error at all)."""
    with pytest.raises(ConfigError) as e:
        load_scenario("home_pose", ["duration=1.0", "ft_filter.cutoff_hz=60", "duration=2.0"])
    assert str(e.value).startswith("--set ft_filter.cutoff_hz (over "), e.value
    fixed = ["ft_filter.warmup_time=0.2", "ft_filter.zero_time=0.1"]  # invalid after the first
    assert load_scenario("home_pose", fixed).ft_filter.zero_time == 0.1


def test_drake_structs_in_a_scenario_round_trip_through_its_yaml(tmp_path):
    """A scenario's Drake structs (simulator, cameras, a variant among them) are written by
    to_yaml and read back, by file and by --set, to the same config."""
    overrides = [
        "simulator.integration_scheme=runge_kutta2",
        "simulator.target_realtime_rate=2.0",
        "perception_model.head.focal=!FocalLength {x: 500, y: 480}",
        "perception_model.left_wrist.center_x=200",
        "perception_model.right_wrist.z_far=3.0",
    ]
    scenario = load_scenario("home_pose", overrides)
    head = scenario.perception_model.head
    assert (head.focal_x(), head.focal_y()) == (500.0, 480.0)
    text = to_yaml(scenario)
    assert "focal: !FocalLength" in text and "integration_scheme: runge_kutta2" in text
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    again = load_typed(Scenario, path)
    assert to_yaml(again) == text
    assert again.perception_model.left_wrist.center_x == 200.0
    assert again.simulator.target_realtime_rate == 2.0


def test_a_bad_drake_struct_value_in_a_file_names_the_file_and_key(tmp_path):
    path = tmp_path / "scenario.yaml"
    path.write_text("perception_model:\n  head:\n    focal: {x: 60}\n")
    with pytest.raises(ConfigError, match=rf"^{path}: perception_model\.head\.focal: expected one"):
        load_typed(Scenario, path)
    path.write_text("simulator:\n  accuracy: .nan\n")
    with pytest.raises(
        ConfigError, match=rf"^{path}: simulator\.accuracy: expected a number in \(0, 1\], got nan$"
    ):
        load_typed(Scenario, path)
    path.write_text("perception_model:\n  head:\n    width: 99999999999\n")
    with pytest.raises(ConfigError, match=r"head\.width: expected a 32-bit integer, got 99999"):
        load_typed(Scenario, path)
