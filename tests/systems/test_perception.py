"""The perception stand-in: rendered detections on the home-pose scene, timing, noise, script."""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import Role
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from canopies_drake.scenarios import CAMERAS, PerceptionConfig, load_robot_config, load_scenario
from canopies_drake.station.sim_station import make_simulated_station
from canopies_drake.station.vineyard import BERRY_RADII, P_PG, PEDUNCLE_LENGTH
from canopies_drake.systems.perception import (
    CAMERA_FRAMES,
    Detection,
    PerceptionRequest,
    ScriptedBunch,
    ScriptedPerception,
    add_perception,
    aim_head_camera,
    bunch_labels,
    camera_info,
    detect_bunches,
    expected_peduncle_pixels,
)

ZERO_INPUTS = {
    "joint_velocity_command": 18,
    "tool_command_left": 2,
    "tool_command_right": 2,
    "wrench_external_W_left": 6,
    "wrench_external_W_right": 6,
}
CONFIG = PerceptionConfig()  # the defaults, noise included
SETTLE = 1.5  # s for the head to reach its pan/tilt command


def grasp_point(bunch):
    return np.add(bunch.peduncle_top, P_PG)


def berries_centre(bunch):
    return np.add(bunch.peduncle_top, [0.0, 0.0, -PEDUNCLE_LENGTH - BERRY_RADII[2]])


class Rig:
    """The home-pose station with cameras and Perception; the head turned toward the bunches."""

    def __init__(self):
        self.scenario = load_scenario("home_pose")
        self.bunches = {b.name: b for b in self.scenario.vineyard.bunches}
        builder = DiagramBuilder()
        self.station = make_simulated_station(self.scenario, load_robot_config())
        station = builder.AddSystem(self.station.diagram)
        self.perception, self.sensors = add_perception(builder, self.station, CONFIG)
        for name in [*ZERO_INPUTS, "head_position_command"]:
            builder.ExportInput(station.GetInputPort(name), name)
        builder.ExportInput(self.perception.GetInputPort("perception_request"), "request")
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        for name, size in ZERO_INPUTS.items():
            self.diagram.GetInputPort(name).FixValue(self.context, np.zeros(size))
        plant, robot = self.station.plant, self.station.robot
        self.plant_context = plant.GetMyContextFromRoot(self.context)
        target = np.mean([grasp_point(b) for b in self.bunches.values()], axis=0)
        self.head = aim_head_camera(plant, self.plant_context, robot, target)
        self.diagram.GetInputPort("head_position_command").FixValue(self.context, self.head)
        self.simulator = Simulator(self.diagram, self.context)
        self.simulator.Initialize()

    def request(self, request_id, camera):
        self.diagram.GetInputPort("request").FixValue(
            self.context, AbstractValue.Make(PerceptionRequest(request_id, camera))
        )

    def advance(self, dt):
        self.simulator.AdvanceTo(self.context.get_time() + dt)

    def out(self, name):
        return self.perception.GetOutputPort(name).Eval(
            self.perception.GetMyContextFromRoot(self.context)
        )

    def images(self, camera):
        """The camera's current label and depth images and X_WC (renders them)."""
        sensor = self.sensors[camera]
        context = sensor.GetMyContextFromRoot(self.context)
        return (
            sensor.label_image_output_port().Eval(context).data[:, :, 0].copy(),
            sensor.depth_image_32F_output_port().Eval(context).data[:, :, 0].copy(),
            sensor.body_pose_in_world_output_port().Eval(context),
        )


@pytest.fixture(scope="module")
def rig():
    """The rig after the head settled and a head request went through (t ≈ SETTLE + latency)."""
    rig = Rig()
    rig.advance(SETTLE)
    rig.t_request = rig.context.get_time()
    rig.request(1, "head")
    # Published at the first update at or after t_request + latency; nothing before that.
    rig.advance(CONFIG.latency - CONFIG.period / 2)
    rig.before = (list(rig.out("detections")), rig.out("detections_request_id").copy())
    rig.advance(CONFIG.period)
    rig.detections = {d.bunch: d for d in rig.out("detections")}
    rig.head_images = rig.images("head")
    return rig


def test_render_labels_are_the_body_indices(rig):
    # MultibodyPlant labels each visual with RenderLabel(body index) unless told otherwise.
    plant = rig.station.plant
    for handle in rig.station.bunches:
        labels = bunch_labels(rig.station)[handle.config.name]
        assert labels.peduncle == int(
            plant.GetBodyByName("peduncle", handle.model_instance).index()
        )
        assert labels.berries == int(plant.GetBodyByName("berries", handle.model_instance).index())
    values = np.unique(rig.head_images[0])
    for labels in bunch_labels(rig.station).values():
        assert labels.berries in values


def test_sensors_sit_on_the_optical_frames(rig):
    plant = rig.station.plant
    for camera in CAMERAS:
        sensor = rig.sensors[camera]
        X_WB = sensor.body_pose_in_world_output_port().Eval(
            sensor.GetMyContextFromRoot(rig.context)
        )
        X_WC = plant.GetFrameByName(CAMERA_FRAMES[camera]).CalcPoseInWorld(rig.plant_context)
        assert X_WB.IsNearlyEqualTo(X_WC, 1e-9)


def test_head_reached_its_command_looking_at_the_bunches(rig):
    measured = rig.station.diagram.GetOutputPort("head_position_measured").Eval(
        rig.station.diagram.GetMyContextFromRoot(rig.context)
    )
    np.testing.assert_allclose(measured, rig.head, atol=0.01)
    # The bunches are to the robot's left and a little up: pan left within its limit, tilt up.
    assert 0.5 < rig.head[0] <= 1.3
    assert -0.5 < rig.head[1] < 0.0


def test_nothing_is_published_before_the_latency(rig):
    detections, request_id = rig.before
    assert detections == [] and request_id[0] == 0
    assert rig.out("detections_request_id")[0] == 1


def test_head_camera_finds_the_unoccluded_peduncles(rig):
    assert set(rig.detections) == {"bunch_0", "bunch_1", "bunch_2"}
    for name in ("bunch_0", "bunch_2"):
        d = rig.detections[name]
        assert d.peduncle_found and d.confidence >= 0.9, (name, d.confidence)
        assert np.linalg.norm(d.p_W_peduncle - grasp_point(rig.bunches[name])) < 0.02
        assert d.camera == "head" and d.request_id == 1
        assert d.time == pytest.approx(rig.t_request, abs=CONFIG.period + 1e-9)


def test_head_camera_sees_the_occluded_bunch_but_not_its_peduncle(rig):
    d = rig.detections["bunch_1"]
    assert not d.peduncle_found and d.confidence < 0.9
    # The leaf hides the top of the berries, so the bunch point sits low but near the berries.
    assert np.linalg.norm(d.p_W_bunch - berries_centre(rig.bunches["bunch_1"])) < 0.08


def test_bunch_points_are_the_berries_centres(rig):
    def error(name):
        return np.linalg.norm(rig.detections[name].p_W_bunch - berries_centre(rig.bunches[name]))

    assert error("bunch_2") < 0.02
    assert error("bunch_0") < 0.04  # cut by the image's left border


def test_hiding_half_a_peduncle_halves_its_confidence(rig):
    label, depth, X_WC = rig.head_images
    labels = bunch_labels(rig.station)
    info = camera_info(CONFIG.head)
    exact = PerceptionConfig(pixel_noise_std=0.0, depth_noise_std=0.0)
    args = dict(camera="head", request_id=1, time=0.0)
    full = {d.bunch: d for d in detect_bunches(label, depth, X_WC, info, labels, exact, **args)}
    rows, _ = np.nonzero(label == labels["bunch_2"].peduncle)
    hidden = label.copy()
    upper = (label == labels["bunch_2"].peduncle) & (
        np.arange(label.shape[0])[:, None] < np.median(rows)
    )
    leaf = rig.station.plant.GetBodyByName("leaf_bunch_1")
    hidden[upper] = int(leaf.index())  # as if a leaf hid the peduncle's upper half
    half = {d.bunch: d for d in detect_bunches(hidden, depth, X_WC, info, labels, exact, **args)}
    assert half["bunch_2"].confidence == pytest.approx(full["bunch_2"].confidence / 2, rel=0.1)
    assert not half["bunch_2"].peduncle_found and half["bunch_0"] == full["bunch_0"]


def test_noise_and_misses_are_seeded_by_the_request(rig):
    label, depth, X_WC = rig.head_images
    labels, info = bunch_labels(rig.station), camera_info(CONFIG.head)

    def run(config, request_id):
        return detect_bunches(
            label, depth, X_WC, info, labels, config, camera="head", request_id=request_id, time=0.0
        )

    assert run(CONFIG, 7) == run(CONFIG, 7)
    assert run(CONFIG, 7) != run(CONFIG, 8)
    assert run(PerceptionConfig(miss_probability=1.0), 7) == []
    reported = [len(run(PerceptionConfig(miss_probability=0.5), i)) for i in range(1, 41)]
    assert 0.3 < np.mean(reported) / 3 < 0.7
    # Depth noise moves the peduncle point along the viewing ray with the configured spread.
    noisy = PerceptionConfig(pixel_noise_std=0.0, depth_noise_std=0.01)
    exact = PerceptionConfig(pixel_noise_std=0.0, depth_noise_std=0.0)
    p_exact = run(exact, 1)[2].p_W_peduncle
    R_CW = X_WC.rotation().inverse().matrix()
    dz = [(R_CW @ (run(noisy, i)[2].p_W_peduncle - p_exact))[2] for i in range(1, 101)]
    assert np.std(dz) == pytest.approx(0.01, rel=0.3)


def test_wrist_camera_request_renders_that_camera(rig):
    rig.request(2, "left_wrist")
    rig.advance(CONFIG.latency + CONFIG.period)
    assert rig.out("detections_request_id")[0] == 2
    assert all(d.camera == "left_wrist" for d in rig.out("detections"))
    label, _, _ = rig.images("left_wrist")
    assert label.shape == (CONFIG.left_wrist.height, CONFIG.left_wrist.width)


def test_expected_pixels_of_a_broadside_peduncle():
    info = camera_info(CONFIG.head)
    for z in (0.5, 1.0):
        n = expected_peduncle_pixels(info, [0.0, 0.0, z], [0.0, -1.0, 0.0])
        assert n == pytest.approx(info.focal_x() * info.focal_y() * 2 * 0.006 * 0.06 / z**2)
    # Seen end-on only the cap shows.
    n = expected_peduncle_pixels(info, [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])
    assert n == pytest.approx(info.focal_x() * info.focal_y() * math.pi * 0.006**2)


# --- Scripted back-end (no rendering) ------------------------------------------------------------


class ScriptedRig:
    def __init__(self, perception):
        self.system = perception
        self.context = perception.CreateDefaultContext()
        self.simulator = Simulator(perception, self.context)

    def request(self, request_id, camera):
        self.system.GetInputPort("perception_request").FixValue(
            self.context, AbstractValue.Make(PerceptionRequest(request_id, camera))
        )

    def advance_to(self, t):
        self.simulator.AdvanceTo(t)
        return (
            self.system.GetOutputPort("detections").Eval(self.context),
            self.system.GetOutputPort("detections_request_id").Eval(self.context)[0],
        )


def test_scripted_back_end_returns_its_table_after_the_latency():
    config = PerceptionConfig(latency=0.3, period=0.05)
    table = {
        "head": {"a": ((0.1, 0.8, 1.7), 0.95), "b": ScriptedBunch((0.4, 0.8, 1.6), 0.5)},
        "right_wrist": {"b": ((0.41, 0.8, 1.6), 0.92)},
    }
    rig = ScriptedRig(ScriptedPerception(table, config))
    assert rig.advance_to(0.5) == ([], 0)  # no request connected: nothing happens
    rig.request(1, "head")
    assert rig.advance_to(0.5 + 0.3 - 0.01) == ([], 0)
    detections, request_id = rig.advance_to(0.5 + 0.3 + 0.06)
    assert request_id == 1 and [d.bunch for d in detections] == ["a", "b"]
    a, b = detections
    np.testing.assert_array_equal(a.p_W_peduncle, [0.1, 0.8, 1.7])
    assert (a.confidence, a.peduncle_found, b.peduncle_found) == (0.95, True, False)
    assert a.time == pytest.approx(0.5, abs=0.05) and a.camera == "head"
    np.testing.assert_allclose(a.p_W_bunch, [0.1, 0.8, 1.7 - PEDUNCLE_LENGTH / 2 - BERRY_RADII[2]])
    # The same request again is not a new run; a new id on another camera is.
    assert rig.advance_to(2.0) == (detections, 1)
    rig.request(2, "right_wrist")
    (d,), request_id = rig.advance_to(2.0 + 0.3 + 0.06)
    assert (d.bunch, d.camera, d.peduncle_found, request_id) == ("b", "right_wrist", True, 2)
    rig.request(3, "left_wrist")  # not in the table: sees nothing
    assert rig.advance_to(3.0) == ([], 3)


def test_a_cloned_context_shares_the_published_state_but_goes_its_own_way():
    """The pipeline's state is copied by reference (it is replaced, never mutated): a clone
    keeps what was published and takes its own requests without touching the original."""
    table = {"head": {"a": ((0.1, 0.8, 1.7), 0.95)}, "left_wrist": {"b": ((0.4, 0.8, 1.6), 0.5)}}
    rig = ScriptedRig(ScriptedPerception(table, PerceptionConfig(latency=0.1)))
    rig.request(1, "head")
    published, _ = rig.advance_to(0.3)
    clone = ScriptedRig(rig.system)
    clone.context = rig.context.Clone()
    clone.simulator = Simulator(clone.system, clone.context)
    assert clone.advance_to(0.3) == (published, 1)
    clone.request(2, "left_wrist")
    assert [d.bunch for d in clone.advance_to(0.6)[0]] == ["b"]
    assert rig.advance_to(0.6) == (published, 1)


def test_scripted_from_bunches_uses_true_grasp_points_and_occlusion():
    bunches = load_scenario("home_pose").vineyard.bunches
    rig = ScriptedRig(ScriptedPerception.from_bunches(bunches, PerceptionConfig(latency=0.0)))
    rig.request(5, "head")
    detections, request_id = rig.advance_to(0.01)
    assert request_id == 5
    for b, d in zip(bunches, detections, strict=True):
        assert d.bunch == b.name and d.peduncle_found == (not b.occluded)
        np.testing.assert_allclose(d.p_W_peduncle, grasp_point(b))


def test_requests_and_config_are_checked():
    with pytest.raises(ValueError, match="camera"):
        PerceptionRequest(1, "tail")
    with pytest.raises(ValueError, match="request_id"):
        PerceptionRequest(0, "head")
    with pytest.raises(ValueError, match="head.fov_x_deg"):
        PerceptionConfig(
            head=dataclasses.replace(PerceptionConfig().head, fov_x_deg=0.0)
        ).validate()
    with pytest.raises(ValueError, match="ScriptedBunch"):
        ScriptedBunch(None, 0.5)


def test_config_loads_from_yaml():
    config = yaml_load_typed(
        schema=PerceptionConfig,
        data="latency: 0.4\nleft_wrist: {width: 320, height: 240}\nseed: 3\n",
        defaults=PerceptionConfig(),
    )
    assert (config.latency, config.left_wrist.width, config.left_wrist.height, config.seed) == (
        0.4,
        320,
        240,
        3,
    )
    assert config.head.width == 640 and config.confidence_threshold == 0.9
    config.validate()


def test_detection_is_immutable():
    d = Detection("a", [0, 0, 1], None, 0.0, "head", 1, 0.0, False)
    with pytest.raises(ValueError):
        d.p_W_bunch[0] = 1.0
    with pytest.raises(AttributeError):
        d.confidence = 1.0


def test_renderer_lives_in_its_own_scene_graph(rig):
    # The station's SceneGraph updates its geometry poses at every plant step (contact); a
    # renderer there would move every visual each step. The cameras' SceneGraph copies the
    # perception geometry, labels included, and is posed only when a camera renders.
    station_graph = rig.station.scene_graph
    assert station_graph.RendererCount() == 0
    scene = rig.diagram.GetSubsystemByName("render_scene")
    render_graph = scene.GetSubsystemByName("scene_graph")
    assert render_graph.HasRenderer(CONFIG.renderer_name)
    source, copy = station_graph.model_inspector(), render_graph.model_inspector()
    perception = Role.kPerception

    def by_key(inspector):
        # Names are unique within a frame and each body has its own label: together, unique.
        keys = {}
        for g in inspector.GetAllGeometryIds(perception):
            label = inspector.GetPerceptionProperties(g).GetProperty("label", "id")
            keys[(int(label), inspector.GetName(g))] = g
        return keys

    source_keys, copy_keys = by_key(source), by_key(copy)
    assert len(source_keys) == len(source.GetAllGeometryIds(perception)) > 20
    assert sorted(copy_keys) == sorted(source_keys)
    # Each copy sits where the station's geometry does, at the rig's current state.
    query = scene.GetOutputPort("query_object").Eval(scene.GetMyContextFromRoot(rig.context))
    station_query = rig.station.diagram.GetOutputPort("query_object").Eval(
        rig.station.diagram.GetMyContextFromRoot(rig.context)
    )
    for key, g in copy_keys.items():
        X_copy = query.GetPoseInWorld(g)
        assert X_copy.IsNearlyEqualTo(station_query.GetPoseInWorld(source_keys[key]), 1e-12)
