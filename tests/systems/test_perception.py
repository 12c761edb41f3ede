"""The perception stand-in: rendered detections on the home-pose scene, timing, noise, script."""

import math

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    RenderCameraCore,
    Role,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraConfig, CameraInfo, RgbdSensor

from canopies_drake.bunch_geometry import BERRY_RADII, P_PG, PEDUNCLE_LENGTH
from canopies_drake.experiment_config import HarvestConfig
from canopies_drake.joint_order import ARM_JOINTS, MEASURED_JOINTS, TORSO_JOINTS
from canopies_drake.kinematics import RobotKinematics
from canopies_drake.leaf_geometry import HEAD_VIEWPOINT, shaded_peduncles
from canopies_drake.perception_config import CAMERAS, PerceptionConfig, make_camera_config
from canopies_drake.robot_config import load_robot_config
from canopies_drake.robot_model import home_positions, robot_index_map
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.sim_station import make_simulated_station
from canopies_drake.systems.harvest_fsm import wrist_view_pose
from canopies_drake.systems.perception import (
    CAMERA_FRAMES,
    Detection,
    PerceptionRequest,
    ScriptedBunch,
    ScriptedPerception,
    add_cameras,
    add_perception,
    aim_head_camera,
    bunch_labels,
    camera_info,
    confidence_of_fraction,
    detect_bunches,
    expected_peduncle_pixels,
    peduncle_silhouette,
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


def _render(sensor, root_context):
    """``sensor``'s label and depth images (first channel) and X_WC in ``root_context``."""
    context = sensor.GetMyContextFromRoot(root_context)
    return (
        sensor.label_image_output_port().Eval(context).data[:, :, 0].copy(),
        sensor.depth_image_32F_output_port().Eval(context).data[:, :, 0].copy(),
        sensor.body_pose_in_world_output_port().Eval(context),
    )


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
        return _render(self.sensors[camera], self.context)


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


def test_hiding_half_a_peduncle_leaves_half_of_it_visible(rig):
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
    assert full["bunch_2"].confidence == 1.0
    # Visible fraction 1/2: a third of the way up the ramp from 0.3 to 0.9.
    assert half["bunch_2"].confidence == pytest.approx(1 / 3, abs=0.05)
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
    head = make_camera_config("head", 640, 480)
    head.focal = CameraConfig.FovDegrees(x=0.0)
    with pytest.raises(ValueError, match=r"^head\.focal\.x: expected a number in \(1, 170\) deg"):
        PerceptionConfig(head=head).validate()
    with pytest.raises(ValueError, match="ScriptedBunch"):
        ScriptedBunch(None, 0.5)


def _camera_before(name: str, width: int, height: int):
    """The (color, depth) render cameras as built before Drake's CameraConfig was used here:
    CameraInfo from the vertical field of view of 69° horizontal with square pixels."""
    fov_y = 2 * math.atan(math.tan(math.radians(69.0) / 2) * height / width)
    core = RenderCameraCore(
        "vtk", CameraInfo(width, height, fov_y), ClippingRange(0.01, 10.0), RigidTransform()
    )
    return ColorRenderCamera(core, False), DepthRenderCamera(core, DepthRange(0.07, 5.0))


@pytest.mark.parametrize("camera", CAMERAS)
def test_drakes_camera_config_gives_the_cameras_they_had(camera):
    """Drake's CameraConfig defaults make the render cameras built before it was used: the
    same ranges and renderer, and intrinsics within 1 ulp (exact for the head; the wrist
    cameras' focal length, from 69° horizontal rather than from the vertical fov, differs in
    its last bit)."""
    config = CONFIG.camera(camera)
    size = (640, 480) if camera == "head" else (424, 240)
    color, depth = config.MakeCameras()
    old_color, old_depth = _camera_before(camera, *size)
    for core, old in ((color.core(), old_color.core()), (depth.core(), old_depth.core())):
        K, K_old = core.intrinsics().intrinsic_matrix(), old.intrinsics().intrinsic_matrix()
        np.testing.assert_array_max_ulp(K, K_old, maxulp=1)
        if camera == "head":
            np.testing.assert_array_equal(K, K_old)
        assert (core.intrinsics().width(), core.intrinsics().height()) == size
        assert (core.clipping().near(), core.clipping().far()) == (0.01, 10.0)
        assert core.renderer_name() == old.renderer_name() == "vtk"
        assert core.sensor_pose_in_camera_body().IsExactlyIdentity()
    assert (depth.depth_range().min_depth(), depth.depth_range().max_depth()) == (0.07, 5.0)
    K = camera_info(config).intrinsic_matrix()
    np.testing.assert_array_equal(K, depth.core().intrinsics().intrinsic_matrix())


def test_the_images_are_those_of_the_cameras_as_built_before(rig):
    """Each camera's label and depth images, rendered where the rig's head looks at the
    bunches, are those of a sensor built the former way on the same render scene."""
    builder = DiagramBuilder()
    station = make_simulated_station(rig.scenario, load_robot_config())
    builder.AddSystem(station.diagram)
    sensors = add_cameras(builder, station, CONFIG)
    scene = next(s for s in builder.GetSystems() if s.get_name() == "render_scene")
    before = {}
    for name in sensors:
        frame = station.plant.GetFrameByName(CAMERA_FRAMES[name], station.robot)
        size = (640, 480) if name == "head" else (424, 240)
        old = builder.AddSystem(
            RgbdSensor(
                scene.frame_id(frame.body()),
                frame.GetFixedPoseInBodyFrame(),
                *_camera_before(name, *size),
            )
        )
        builder.Connect(scene.GetOutputPort("query_object"), old.query_object_input_port())
        before[name] = old
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = station.plant.GetMyContextFromRoot(context)
    station.plant.SetPositions(
        plant_context,
        station.robot,
        rig.station.plant.GetPositions(rig.plant_context, rig.station.robot),
    )
    for name in CAMERAS:
        label, depth, X_WC = _render(sensors[name], context)
        label_old, depth_old, X_WC_old = _render(before[name], context)
        assert len(np.unique(label)) > 1, name  # something in view
        np.testing.assert_array_equal(label, label_old)
        np.testing.assert_array_equal(depth, depth_old)
        np.testing.assert_array_equal(X_WC.GetAsMatrix4(), X_WC_old.GetAsMatrix4())


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("fps", 30.0, r"head\.fps: expected 10\.0 \(the cameras render on request"),
        ("rgb", True, r"head\.rgb: expected False"),
        ("label", False, r"head\.label: expected True \(the detector reads the label image"),
        ("lcm_bus", "cameras", r"head\.lcm_bus: expected 'default'"),
        ("output_delay", 0.1, r"head\.output_delay: expected 0\.0"),
        ("name", "front", r"head\.name: expected 'head' \(the camera's key\)"),
        ("center_x", 700.0, r"head\.center_x: expected a number in \[0, 640\] px"),
        ("z_far", 20.0, r"head\.clipping_near, z_near, z_far, clipping_far: expected finite"),
    ],
)
def test_camera_fields_the_cameras_do_not_take_are_refused(key, value, expected):
    head = make_camera_config("head", 640, 480)
    setattr(head, key, value)
    with pytest.raises(ValueError, match=f"^{expected}"):
        PerceptionConfig(head=head).validate()


def test_a_camera_pose_offset_is_refused_with_its_value():
    head = make_camera_config("head", 640, 480)
    head.X_PB = yaml_load_typed(schema=type(head.X_PB), data="translation: [0, 0, 0.1]")
    with pytest.raises(
        ValueError, match=r"^head\.X_PB: expected translation: \[0\.0, 0\.0, 0\.0\]"
    ):
        PerceptionConfig(head=head).validate()


def test_a_focal_length_and_a_principal_point_are_honoured():
    head = make_camera_config("head", 640, 480)
    head.focal = CameraConfig.FocalLength(x=500.0)
    head.center_x = 300.0
    PerceptionConfig(head=head).validate()
    info = camera_info(head)
    assert (info.focal_x(), info.focal_y(), info.center_x()) == (500.0, 500.0, 300.0)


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
    assert render_graph.HasRenderer(CONFIG.head.renderer_name)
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


# --- Confidence: the visible fraction of the peduncle --------------------------------------------

EXACT = PerceptionConfig(pixel_noise_std=0.0, depth_noise_std=0.0)


class PosedScene:
    """A scenario's station and cameras posed directly (no simulation): the robot at home
    with the head aimed at the bunches as the diagram aims it, or an arm moved by inverse
    kinematics so that its wrist camera looks from a given viewpoint."""

    def __init__(self, scenario):
        self.scenario = scenario
        self.bunches = {b.name: b for b in scenario.vineyard.layout()}
        self.robot = load_robot_config()
        builder = DiagramBuilder()
        self.station = make_simulated_station(scenario, self.robot)
        builder.AddSystem(self.station.diagram)
        self.sensors = add_cameras(builder, self.station, EXACT)
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.labels = bunch_labels(self.station)
        plant = self.station.plant
        self.q = home_positions(self.robot, scenario.initial_base_pose)
        self.station.set_robot_positions(self.context, self.q)
        middle = np.mean([b.peduncle_top for b in self.bunches.values()], axis=0)
        plant_context = plant.GetMyContextFromRoot(self.context)
        self.head = aim_head_camera(plant, plant_context, self.station.robot, middle)
        self.station.set_robot_positions(self.context, self.q, self.head)
        self.kinematics = RobotKinematics(self.robot).plant

    def images(self, camera):
        return _render(self.sensors[camera], self.context)

    def detect(self, camera, label=None):
        image, depth, X_WC = self.images(camera)
        label = image if label is None else label
        info = camera_info(EXACT.camera(camera))
        detections = detect_bunches(
            label, depth, X_WC, info, self.labels, EXACT, camera=camera, request_id=1, time=0.0
        )
        return {d.bunch: d for d in detections}

    def look_from(self, side, p_WT, quat) -> bool:
        """Moves ``side``'s arm and the torso (base parked) so that its TCP is at (p_WT,
        quat); False (and the robot unchanged) when inverse kinematics finds no solution."""
        plant = self.kinematics
        instance = plant.GetModelInstanceByName("canopies_robot")
        iq, _ = robot_index_map(plant, instance, MEASURED_JOINTS)
        ik = InverseKinematics(plant)
        q0 = plant.GetPositions(plant.CreateDefaultContext(), instance)
        q0[iq] = self.q
        free = {iq[MEASURED_JOINTS.index(n)] for n in (*ARM_JOINTS[side], *TORSO_JOINTS)}
        for i in set(range(len(q0))) - free:
            ik.prog().AddBoundingBoxConstraint(q0[i], q0[i], ik.q()[i])
        tcp = plant.GetFrameByName(f"{side}_tcp", instance)
        p = np.asarray(p_WT)
        ik.AddPositionConstraint(tcp, np.zeros(3), plant.world_frame(), p - 1e-3, p + 1e-3)
        R = RotationMatrix(Quaternion(np.asarray(quat)))
        ik.AddOrientationConstraint(tcp, RotationMatrix(), plant.world_frame(), R, 0.01)
        ik.prog().AddQuadraticErrorCost(np.eye(len(q0)), q0, ik.q())
        ik.prog().SetInitialGuess(ik.q(), q0)
        result = Solve(ik.prog())
        if not result.is_success():
            return False
        q = self.q.copy()
        q[:] = result.GetSolution(ik.q())[iq]
        self.station.set_robot_positions(self.context, q, self.head)
        return True

    def wrist_views(self, name, config=None):
        """(view index, wrist detection of bunch ``name``) from each of the FSM's viewpoints
        (aimed at the true grasp point) that inverse kinematics reaches, the robot back home
        after each."""
        config = config or HarvestConfig()
        bunch = self.bunches[name]
        side = "left" if bunch.peduncle_top[1] > self.q[1] else "right"
        torso_W = np.add(self.q[:2], [-0.25, 0.0]).tolist() + [0.0]
        seen = []
        for k, (azimuth, elevation) in enumerate(config.views):
            p, quat, _ = wrist_view_pose(
                grasp_point(bunch),
                torso_W,
                azimuth,
                elevation,
                config.view_distance,
                config.wrist_camera_T,
            )
            if self.look_from(side, p, quat):
                seen.append((k, self.detect(f"{side}_wrist").get(name)))
            self.station.set_robot_positions(self.context, self.q, self.head)
        return seen


def random_row(seed):
    return load_scenario("random_row_harvest", [f"vineyard.random_bunches.seed={seed}"])


def test_the_confidence_is_a_ramp_of_the_visible_fraction():
    ramp = [confidence_of_fraction(f, CONFIG) for f in (0.0, 0.3, 0.5, 0.6, 0.84, 0.9, 1.0, 1.1)]
    assert ramp == pytest.approx([0.0, 0.0, 1 / 3, 0.5, 0.9, 1.0, 1.0, 1.0])
    other = PerceptionConfig(visible_fraction_zero=0.5, visible_fraction_full=0.7)
    assert confidence_of_fraction(0.6, other) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="visible_fraction_full"):
        PerceptionConfig(visible_fraction_zero=0.5, visible_fraction_full=0.5).validate()


def test_the_area_model_is_right_and_the_pixel_count_of_a_thin_stem_is_not_its_area():
    """Why the former confidence (pixels over the analytic area) read 0.84-0.91 for visible
    stems: the rendered outline is the analytic one, but a stem a few pixels wide covers a
    whole pixel more or less in every row, depending on where its edges fall."""
    ratios = []
    for seed in (1, 2, 4):
        scene = PosedScene(random_row(seed))
        label, _, X_WC = scene.images("head")
        info = camera_info(EXACT.head)
        R_CW = X_WC.rotation().inverse().matrix()
        for name, bunch in scene.bunches.items():
            if bunch.occluded:
                continue
            p_C = X_WC.inverse() @ grasp_point(bunch)
            outline = peduncle_silhouette(info, p_C, R_CW @ [0.0, 0.0, 1.0])
            x, y = outline.T
            area = abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)) / 2
            assert expected_peduncle_pixels(info, p_C, R_CW[:, 2]) == pytest.approx(area, rel=0.02)
            rows = np.unique(np.nonzero(label == scene.labels[name].peduncle)[0])
            pixels = np.count_nonzero(label == scene.labels[name].peduncle)
            assert abs(pixels - area) <= len(rows) + 5  # a pixel per row, and the berries
            ratios.append(pixels / area)
    assert min(ratios) < 0.92 and max(ratios) > 1.05, ratios


@pytest.mark.parametrize("seed", range(1, 13))
def test_the_head_camera_is_sure_of_every_visible_peduncle_of_a_random_row(seed):
    scene = PosedScene(random_row(seed))
    detections = scene.detect("head")
    for name, bunch in scene.bunches.items():
        d = detections[name]
        if bunch.occluded:
            assert d.confidence < 0.5 and not d.peduncle_found, (name, d.confidence)
        else:
            assert d.confidence >= 0.95 and d.peduncle_found, (name, d.confidence)


HEIGHTS = [1.40, 1.53, 1.67, 1.80]


@pytest.fixture(scope="module", params=[HEIGHTS, HEIGHTS[::-1]], ids=["rising", "falling"])
def tall_row(request):
    """Four visible bunches along the row at peduncle tops of 1.40-1.80 m (cane at 1.85 m)."""
    bunches = ", ".join(
        f"{{name: b{i}, peduncle_top: [{x}, 0.78, {z}], mass: 0.3}}"
        for i, (x, z) in enumerate(zip((-0.2, 0.1, 0.4, 0.7), request.param, strict=True))
    )
    scenario = load_scenario(
        "home_pose", ["vineyard.cane_height=1.85", f"vineyard.bunches=[{bunches}]"]
    )
    return PosedScene(scenario)


def test_visible_peduncles_at_every_height_and_along_the_row_score_at_least_0_95(tall_row):
    detections = tall_row.detect("head")
    for name in tall_row.bunches:
        assert detections[name].confidence >= 0.95, (name, detections[name].confidence)
    for name in tall_row.bunches:
        views = [(k, d) for k, d in tall_row.wrist_views(name) if d is not None]
        assert views, name  # some viewpoint of the FSM reaches it
        # From any reachable viewpoint whose camera sees the stem whole (another bunch may
        # stand in front of it from a slanted one), the wrist camera is sure of it.
        assert max(d.confidence for _, d in views) >= 0.95, (name, views)
        straight = dict(views).get(0)
        if straight is not None:
            assert straight.confidence >= 0.95, (name, straight.confidence)


def test_a_peduncle_behind_its_leaves_scores_below_0_5_from_every_camera():
    scene = PosedScene(load_scenario("home_pose"))
    assert scene.detect("head")["bunch_1"].confidence < 0.5
    views = scene.wrist_views("bunch_1")
    assert len(views) >= 4  # most viewpoints reachable; none sees past the leaves
    for k, d in views:
        assert d is None or d.confidence < 0.5, (k, d.confidence)


def test_a_peduncle_hidden_from_the_head_only_is_seen_from_a_wrist_viewpoint():
    scene = PosedScene(load_scenario("wrist_retry_harvest"))
    (name,) = scene.bunches
    head = scene.detect("head")[name]
    assert head.confidence < 0.5 and not head.peduncle_found
    confidences = {k: (d.confidence if d else 0.0) for k, d in scene.wrist_views(name)}
    assert confidences[0] < 0.5  # straight on, the leaf is in the way too
    assert max(confidences.values()) >= 0.95, confidences


def _slide_a_leaf(scene, camera, name, axis, reverse=False):
    """The detections of ``name`` as a leaf label covers its peduncle pixels one image row
    (axis 0) or column (axis 1) more at a time, from the top / left (or the other side), with
    the fraction of them still visible."""
    label, _, _ = scene.images(camera)
    stem = label == scene.labels[name].peduncle
    leaf = int(scene.station.plant.GetBodyByName("cane").index())
    lines = np.unique(np.nonzero(stem)[axis])
    lines = lines[::-1] if reverse else lines
    out = []
    for k in range(len(lines) + 1):
        covered = label.copy()
        hide = np.isin(np.indices(label.shape)[axis], lines[:k]) & stem
        covered[hide] = leaf
        out.append((1 - hide.sum() / stem.sum(), scene.detect(camera, covered)[name]))
    return out


@pytest.mark.parametrize(
    "camera, axis, reverse",
    [
        ("head", 0, False),
        ("head", 0, True),
        ("head", 1, False),
        ("left_wrist", 1, False),
        ("left_wrist", 0, True),
    ],
)
def test_the_confidence_falls_with_the_hidden_fraction_as_a_leaf_slides_over(camera, axis, reverse):
    scene = PosedScene(load_scenario("home_pose"))
    if camera != "head":  # the wrist camera straight on (its image rolled: the stem across)
        config = HarvestConfig()
        p, quat, _ = wrist_view_pose(
            grasp_point(scene.bunches["bunch_2"]),
            [-0.25, 0.0, 0.0],
            0.0,
            0.0,
            config.view_distance,
            config.wrist_camera_T,
        )
        assert scene.look_from("left", p, quat)
    slide = _slide_a_leaf(scene, camera, "bunch_2", axis, reverse)
    assert len(slide) > 6
    confidence = [d.confidence for _, d in slide]
    assert confidence[0] >= 0.95 and confidence[-1] == 0.0
    assert all(b <= a for a, b in zip(confidence, confidence[1:], strict=False)), confidence
    # The ramp of the fraction of the stem's pixels left in view, to a pixel row or column.
    for f_true, d in slide:
        assert d.confidence == pytest.approx(confidence_of_fraction(f_true, EXACT), abs=0.08)


def test_the_scripted_confidences_sit_in_the_rendered_detectors_bands():
    config = PerceptionConfig()
    assert config.scripted_visible_confidence >= 0.95
    assert config.scripted_occluded_confidence < 0.5
    bunches = load_scenario("wrist_retry_harvest").vineyard.bunches
    perception = ScriptedPerception.from_bunches(bunches, PerceptionConfig(latency=0.0))
    rig = ScriptedRig(perception)
    for request_id, camera in enumerate(CAMERAS, start=1):
        rig.request(request_id, camera)
        (d,), _ = rig.advance_to(0.1 * request_id)
        assert d.peduncle_found == (camera != "head"), camera


@pytest.mark.parametrize(
    ("hidden_from", "x", "offset"),
    [("all", 0.4, 0.18), ("all", 0.4, 0.22), ("all", 0.2, -0.18), ("head", 0.2, 0.30)]
    + [("head", 0.0, 0.26), ("head", 0.0, 0.22)],
)
def test_a_neighbours_leaf_hides_what_the_line_of_sight_model_says(hidden_from, x, offset):
    """The row generator's model of a leaf's shadow (lines of sight from the head camera to
    the stem, :func:`shaded_peduncles` without margin) against the rendered head camera."""
    bunches = (
        f"[{{name: a, peduncle_top: [{x}, 0.78, 1.62], mass: 0.3, occluded: true, "
        f"hidden_from: {hidden_from}}}, {{name: b, peduncle_top: [{x + offset}, 0.78, 1.62]}}]"
    )
    scene = PosedScene(
        load_scenario(
            "random_row_harvest", ["vineyard.random_bunches.count=0", f"vineyard.bunches={bunches}"]
        )
    )
    _, _, X_WC = scene.images("head")
    a, b = scene.bunches["a"], scene.bunches["b"]
    shaded = bool(shaded_peduncles([b], [a], X_WC.translation(), margin=0.0))
    confidence = scene.detect("head")["b"].confidence
    assert (confidence < 0.5) == shaded and (confidence >= 0.95) == (not shaded), confidence
    np.testing.assert_allclose(X_WC.translation(), HEAD_VIEWPOINT, atol=0.02)  # moves with the aim


@pytest.mark.parametrize("x", [-0.3, 0.4, 0.7])
def test_a_leaf_hides_a_peduncle_from_the_head_only_anywhere_along_the_row(x):
    """The head-only leaf hangs on the head camera's line of sight, so it hides the peduncle
    from a slanted one too (straight in front of it, the head saw it from x = 0.3 m on), and
    a wrist viewpoint still finds it."""
    bunch = f"[{{name: a, peduncle_top: [{x}, 0.78, 1.6], occluded: true, hidden_from: head}}]"
    scene = PosedScene(
        load_scenario(
            "random_row_harvest", ["vineyard.random_bunches.count=0", f"vineyard.bunches={bunch}"]
        )
    )
    assert scene.detect("head")["a"].confidence < 0.5
    confidences = {k: (d.confidence if d else 0.0) for k, d in scene.wrist_views("a")}
    assert max(confidences.values()) >= 0.95, confidences
