"""The tunables of the layers as scenario fields: ``--set`` overrides reach the built systems,
bad values name the key, and the defaults are the constants the diagram used to hard-code."""

import dataclasses
import time

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import ApplySimulatorConfig, ExtractSimulatorConfig, Simulator
from pydrake.systems.primitives import ConstantVectorSource

from canopies_drake import diagram, runner
from canopies_drake.config import ConfigError, schema_fields
from canopies_drake.controller_config import FTFilterConfig
from canopies_drake.experiment_config import OperatorConfig
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.leaf_geometry import shaded_peduncles
from canopies_drake.perception_config import CAMERAS, PerceptionConfig
from canopies_drake.scenarios import Scenario, load_scenario, resolve, scenario_path
from canopies_drake.station_config import BunchConfig
from canopies_drake.systems.ft_filter import WristFTFilter

HARVEST = "semi_autonomous_harvest"  # rendered perception, one occluded bunch
LAB = "hand_guiding_validation"  # pushes toward points: the lab operator's guidance law


def _leaves(prefix: str, schema) -> list[tuple[str, type]]:
    """(dotted path, type) of every scalar field under ``prefix`` of dataclass ``schema`` (a
    Drake struct's: :data:`CAMERA_FIELDS`)."""
    leaves = []
    for f in dataclasses.fields(schema):
        if dataclasses.is_dataclass(f.type):
            leaves += _leaves(f"{prefix}.{f.name}", f.type)
        elif schema_fields(f.type) is None:
            leaves.append((f"{prefix}.{f.name}", f.type))
    return leaves


#: The fields of Drake's CameraConfig that the cameras take as plain values (the focal: below).
CAMERA_FIELDS = [
    ("width", int),
    ("height", int),
    ("clipping_near", float),
    ("clipping_far", float),
    ("z_near", float),
    ("z_far", float),
    ("renderer_name", str),
]

NEW_FIELDS = (
    [("harvest.period", float)]
    + [
        leaf
        for prefix, schema in (
            ("operator", OperatorConfig),
            ("lab.operator", OperatorConfig),
            ("perception_model", PerceptionConfig),
            ("ft_filter", FTFilterConfig),
        )
        for leaf in _leaves(prefix, schema)
    ]
    + [(f"perception_model.{c}.{k}", tp) for c in CAMERAS for k, tp in CAMERA_FIELDS]
)
NUMERIC = [(path, tp) for path, tp in NEW_FIELDS if tp in (int, float)]


def _get(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def _other(value):
    """A valid value other than the default ``value`` (half of it, or a small one)."""
    if isinstance(value, str):
        return f"{value}_2"
    if isinstance(value, int):
        return value // 2 if value > 1 else value + 1
    return value / 2 if value else 0.1


def _overrides(prefix: str) -> list[str]:
    """``--set`` overrides of every new field under ``prefix``, each to another valid value."""
    defaults = Scenario()
    paths = [path for path, _ in NEW_FIELDS if path.startswith(prefix + ".")]
    return [f"{path}={_other(_get(defaults, path))}" for path in paths]


#: Fields whose half would break a constraint with another field: a value that keeps it.
OTHER_VALUES = {"ft_filter.warmup_time": 0.8}  # the zeroing window must fit in the warm-up


@pytest.mark.parametrize("path", [path for path, _ in NEW_FIELDS], ids=str)
def test_each_new_field_takes_a_set_override(path):
    value = OTHER_VALUES.get(path, _other(_get(Scenario(), path)))
    scenario = load_scenario(HARVEST, [f"{path}={value}"])
    assert _get(scenario, path) == value


def _bad_values():
    for path, tp in NUMERIC:
        yield from ((path, v) for v in ((".nan", ".inf", "-1.0") if tp is float else ("-1",)))
    yield from [
        ("perception_model.confidence_threshold", "1.5"),
        ("perception_model.miss_probability", "1.5"),
        ("perception_model.scripted_visible_confidence", "1.01"),
        ("perception_model.scripted_occluded_confidence", "2"),
        ("perception_model.head.focal", "!FovDegrees {x: 170}"),
        ("perception_model.head.focal", "!FocalLength {x: 1e6}"),
        ("perception_model.head.focal", "!Fov {x: 60}"),  # not an alternative
        ("perception_model.head.focal.x", "60"),  # untagged: Drake would take it for pixels
        ("perception_model.head.z_far", "20.0"),  # beyond clipping_far
        ("perception_model.head.fps", "30"),  # the cameras render on request
        ("perception_model.left_wrist.X_PB", "{translation: [0, 0, 0.1]}"),
        ("perception_model.right_wrist.label", "false"),
        ("simulator.integration_scheme", "rk9"),
        ("simulator.accuracy", "0"),
        ("simulator.max_step_size", "1e9"),
        ("simulator.start_time", "1.0"),
        ("simulator.target_realtime_rate", "-1"),
        ("simulator.use_error_control", "3"),
        ("lcm_buses.default.lcm_url", "http://localhost"),
        ("perception_model.right_wrist.height", "4"),
        ("ft_filter.hysteresis", "1.5"),
        ("ft_filter.cutoff_hz", "50.0"),  # the Nyquist frequency of the 10 ms filter
    ]


@pytest.mark.parametrize(("path", "value"), list(_bad_values()), ids=str)
def test_a_bad_value_is_one_line_naming_the_override_and_key(path, value):
    with pytest.raises(ConfigError) as e:
        load_scenario(HARVEST, [f"{path}={value}"])
    message = str(e.value)
    parent, name = path.rsplit(".", 1)
    assert "\n" not in message
    # The --set argument is named, not the scenario file it applies over.
    assert message.startswith(f"--set {path} (over {scenario_path(HARVEST)}): "), message
    # The camera ranges are checked together: "...head.clipping_near, z_near, ...: expected".
    assert f" {parent}." in message and name in message.split(": expected")[0], message
    assert "expected" in message and "got" in message, message


def test_defaults_are_the_constants_the_diagram_used():
    s = Scenario()
    assert s.operator == OperatorConfig(
        reaction_delay=2.0,
        stiffness=60.0,
        damping=20.0,
        max_force=15.0,
        tolerance=0.015,
        release_speed=0.02,
        release_hold=0.3,
    )
    assert s.lab.operator == dataclasses.replace(s.operator, stiffness=150.0, max_force=30.0)
    assert s.harvest.period == 0.02
    p = s.perception_model
    assert (p.confidence_threshold, p.latency, p.period, p.min_bunch_pixels) == (0.9, 0.2, 0.05, 30)
    assert (p.pixel_noise_std, p.depth_noise_std, p.miss_probability, p.seed) == (0.5, 0.003, 0, 0)
    assert (p.scripted_visible_confidence, p.scripted_occluded_confidence) == (0.97, 0.3)
    assert (p.head.width, p.head.height, p.left_wrist.width, p.right_wrist.height) == (
        640,
        480,
        424,
        240,
    )
    f = s.ft_filter
    assert (f.cutoff_hz, f.threshold_sigma, f.force_floor, f.torque_floor) == (20, 4.5, 0.1, 0.01)
    assert (f.hysteresis, f.min_contact_time, f.min_release_time) == (0.5, 0.01, 0.05)
    assert (f.added_mass_window, f.warmup_time) == (0.2, 0.5)
    assert (f.zero_time, f.drift_time_constant) == (0.35, 20.0)  # zeroing (issue: F/T bias)


class _RecordingFilter(WristFTFilter):
    """A WristFTFilter that keeps the thresholds and config it was built with."""

    built: list = []

    def __init__(self, robot, side, payload, thresholds, config=None, period=0.002):
        super().__init__(robot, side, payload, thresholds, config, period)
        self.built.append((thresholds, config, period))


@pytest.fixture
def recording_filters(monkeypatch):
    monkeypatch.setattr(diagram, "WristFTFilter", _RecordingFilter)
    monkeypatch.setattr(_RecordingFilter, "built", [])
    return _RecordingFilter.built


def _check_filters(built, scenario):
    ft, wrist = scenario.ft_filter, scenario.station.wrist_ft
    assert len(built) == 2
    std = np.array([wrist.force_noise_std] * 3 + [wrist.torque_noise_std] * 3)
    floor = np.array([ft.force_floor] * 3 + [ft.torque_floor] * 3)
    for thresholds, config, period in built:
        assert config == ft and period == scenario.station.time_step
        np.testing.assert_allclose(thresholds.threshold, ft.threshold_sigma * std + floor)


def test_harvest_overrides_reach_the_built_systems(recording_filters):
    overrides = []
    for prefix in ("operator", "perception_model", "ft_filter"):
        overrides += _overrides(prefix)
    scenario = load_scenario(HARVEST, overrides + ["harvest.period=0.04"])
    assert scenario.operator != OperatorConfig() and scenario.ft_filter != FTFilterConfig()
    h = diagram.build_harvest_diagram(scenario)
    assert h.systems["human_operator"].config == scenario.operator
    assert h.systems["perception"].config == scenario.perception_model
    assert h.systems["harvest_fsm"].config.period == 0.04
    _check_filters(recording_filters, scenario)
    for name in ("head", "left_wrist", "right_wrist"):
        camera = scenario.perception_model.camera(name)
        core = h.diagram.GetSubsystemByName(f"camera_{name}").default_depth_render_camera().core()
        intrinsics = core.intrinsics()
        assert (intrinsics.width(), intrinsics.height()) == (camera.width, camera.height)
        assert (intrinsics.focal_x(), intrinsics.focal_y()) == (camera.focal_x(), camera.focal_y())
        assert core.renderer_name() == camera.renderer_name == "vtk_2"
        assert (core.clipping().near(), core.clipping().far()) == (
            camera.clipping_near,
            camera.clipping_far,
        )
        depth = h.diagram.GetSubsystemByName(f"camera_{name}").default_depth_render_camera()
        assert (depth.depth_range().min_depth(), depth.depth_range().max_depth()) == (
            camera.z_near,
            camera.z_far,
        )


def test_lab_overrides_reach_the_built_systems(recording_filters):
    scenario = load_scenario(LAB, _overrides("lab.operator") + _overrides("ft_filter"))
    assert scenario.lab.operator != Scenario().lab.operator
    h = diagram.build_lab_diagram(scenario)
    assert h.systems["human_operator"].config == scenario.lab.operator
    _check_filters(recording_filters, scenario)


def test_scripted_perception_and_fsm_timing_come_from_the_scenario():
    """The scripted detector reports the scenario's confidence for the occluded bunch, judged
    by the scenario's threshold, after its latency; the FSM acts on it at its own period."""
    scenario = load_scenario(
        HARVEST,
        [
            "perception=scripted",
            "perception_model.scripted_occluded_confidence=0.42",
            "perception_model.confidence_threshold=0.4",
            "perception_model.latency=0.0",
            "harvest.head_settle_time=0.1",
            "harvest.period=0.07",
        ],
    )
    h = diagram.build_harvest_diagram(scenario)
    simulator = Simulator(h.diagram)
    simulator.AdvanceTo(0.3)
    context = h.systems["harvest_fsm"].GetMyContextFromRoot(simulator.get_context())
    events = h.systems["harvest_fsm"].GetOutputPort("events").Eval(context)
    # Request 2 at the first FSM update after 0.1 s (0.14), taken by perception at 0.15 and
    # published at once; the FSM sees it at its next update, 0.21 (not on the 0.02 s grid).
    (grasp,) = [e for e in events if e.phase == "pre_grasp"]
    assert grasp.time == pytest.approx(0.21)
    detail = dict(grasp.detail)
    assert detail["camera"] == "head" and detail["confidence"] == 0.42


def test_the_fsm_approaches_from_the_models_torso_axis():
    """The approach origin, once the diagram's constant [-0.25, 0, 1] (only x, y count), is the
    model's torso yaw axis."""
    robot, _ = resolve(Scenario())
    plant = RobotKinematics(robot).plant
    p_B = diagram.torso_axis_in_base(plant, plant.GetModelInstanceByName("canopies_robot"))
    np.testing.assert_array_equal(p_B[:2], [-0.25, 0.0])


def _base_speed_limits(scenario) -> np.ndarray:
    ctrl = diagram.build_harvest_diagram(scenario).systems["hqp_controller"]
    limits = ctrl.hierarchy.task("joint_limits")
    return np.r_[limits.v_lo[:2], limits.v_hi[:2]]


def test_the_base_is_parked_while_harvesting_unless_the_scenario_frees_it():
    scripted = ["perception=scripted"]
    assert not np.any(_base_speed_limits(load_scenario(HARVEST, scripted)))
    free = load_scenario(HARVEST, [*scripted, "harvest.held=[]"])
    headroom = resolve(free)[1].velocity_headroom  # the commands keep it under the limits
    expected = np.multiply([-0.5, -0.5, 0.5, 0.5], headroom)
    np.testing.assert_allclose(_base_speed_limits(free), expected)
    with pytest.raises(ConfigError, match=r"harvest.held: unknown commanded velocity 'base_w'"):
        load_scenario(HARVEST, ["harvest.held=[base_w]"])


def _old_pairwise_row(vineyard):
    """The random bunches (x, z, occluded) as the row was drawn before the sorted-gap check
    and the leaf-shadow rule: every pair's gap, O(n²) per draw."""
    spec = vineyard.random_bunches
    rng = np.random.default_rng(spec.seed)
    listed = [b.peduncle_top[0] for b in vineyard.bunches]
    for _ in range(1000):
        xs = rng.uniform(*spec.x_range, size=spec.count)
        every = np.concatenate((listed, xs))
        gaps = np.abs(every[:, None] - every[None, :])
        np.fill_diagonal(gaps, np.inf)
        if len(every) < 2 or gaps.min() >= spec.min_spacing:
            row = []
            for x in sorted(float(x) for x in xs):
                z = vineyard.cane_height - float(rng.uniform(*spec.depth_range))
                rng.uniform(*spec.mass_range)
                row.append((x, z, bool(rng.uniform() < spec.occluded_probability)))
            return row
    return None


def _shaded(row, vineyard) -> bool:
    bunches = [
        BunchConfig(f"b{i}", [x, vineyard.cane_y, z], occluded=occluded)
        for i, (x, z, occluded) in enumerate(row)
    ]
    hiders = [b for b in bunches if b.occluded]
    return bool(shaded_peduncles(bunches, hiders, vineyard.viewpoint))


def test_random_rows_are_those_drawn_before_unless_a_leaf_hid_a_neighbour():
    changed = []
    for seed in range(12):
        vineyard = load_scenario(
            "random_row_harvest", [f"vineyard.random_bunches.seed={seed}"]
        ).vineyard
        drawn = [
            (b.peduncle_top[0], b.peduncle_top[2], b.occluded)
            for b in vineyard.layout()
            if b.name.startswith("random_")
        ]
        old = _old_pairwise_row(vineyard)
        assert not _shaded(drawn, vineyard)
        if _shaded(old, vineyard):
            changed.append(seed)
        else:
            assert drawn == old, seed
    assert changed == [9]  # random_1's leaf hid random_2 (0.20 m beyond it) from the head


def test_the_largest_random_row_draws_at_once_and_one_that_cannot_fit_fails_at_once():
    start = time.monotonic()
    full = ["vineyard.bunches=[]", "vineyard.random_bunches.count=100"]
    row = load_scenario("home_pose", [*full, "vineyard.random_bunches.min_spacing=0.0"])
    assert len(row.vineyard.layout()) == 100
    with pytest.raises(ConfigError, match="random_bunches: cannot place 100 bunches 0.01 m apart"):
        load_scenario("home_pose", [*full, "vineyard.random_bunches.min_spacing=0.01"])
    assert time.monotonic() - start < 10


def test_the_default_simulator_config_is_a_fresh_simulators_own():
    """Applying the scenario's default SimulatorConfig changes nothing: it is the config of a
    Simulator as Drake makes it (the runner's before it took the scenario's)."""
    fresh = ExtractSimulatorConfig(Simulator(ConstantVectorSource([0.0])))
    assert yaml_dump_typed(Scenario().simulator) == yaml_dump_typed(fresh)


@pytest.mark.parametrize("live", [False, True])
def test_the_runner_applies_the_scenarios_simulator_config_and_live_paces_it(live, monkeypatch):
    simulators = []

    def apply(config, simulator):
        ApplySimulatorConfig(config, simulator)
        simulators.append(simulator)

    monkeypatch.setattr(runner, "ApplySimulatorConfig", apply)
    overrides = ["duration=0.02", "simulator.publish_every_time_step=true"]
    scenario = load_scenario("home_pose", overrides + ["simulator.target_realtime_rate=50"])
    runner.simulate(scenario, live=live)
    (simulator,) = simulators
    config = ExtractSimulatorConfig(simulator)
    assert config.publish_every_time_step
    assert config.target_realtime_rate == (1.0 if live else 50.0)


KHZ = ["controller.rate_hz=1000", "station.time_step=0.001"]


def test_controller_rate_hz_ticks_the_same_hqp_at_that_rate():
    """controller.rate_hz replaces the controller file's period and nothing else; the plant
    must step at least as often."""
    base, fast = load_scenario("autonomous_harvest"), load_scenario("autonomous_harvest", KHZ)
    (_, slow_controller), (_, fast_controller) = resolve(base), resolve(fast)
    assert slow_controller.period == 0.01 and fast_controller.period == 0.001
    assert dataclasses.replace(fast_controller, period=0.01) == slow_controller
    # The controller, the FSM and the trajectory generator tick as unrestricted updates: ten
    # times as many update times over the same 50 ms.
    updates = []
    for scenario in (base, fast):
        simulator = Simulator(diagram.build_harvest_diagram(scenario).diagram)
        simulator.Initialize()
        simulator.AdvanceTo(0.0505)
        updates.append(simulator.get_num_unrestricted_updates())
    # The initialization's, then t = 0, 0.01, ..., 0.05 and t = 0, 0.001, ..., 0.05.
    assert updates == [1 + 6, 1 + 51], updates
    with pytest.raises(ConfigError, match=r"station.time_step: expected <= 1 / controller.rate_"):
        load_scenario("autonomous_harvest", KHZ[:1])
