"""The recording's markers: the safety geometry's sizes and roles, and the signal markers'
animation frames in Meshcat's StaticHtml (no browser: the HTML's commands are decoded)."""

import base64
import re
import struct

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from canopies_drake.joint_order import SIDES
from canopies_drake.runner import run
from canopies_drake.safety_geometry import safety_shapes
from canopies_drake.scenarios import load_scenario, resolve
from canopies_drake.station.sim_station import make_simulated_station
from canopies_drake.systems.markers import MARKERS_PATH, RecordingMarkers
from canopies_drake.systems.perception import Detection

FPS = 20.0


def _unpack(data: bytes, i: int = 0):
    """(value, next index) of the msgpack object at ``data[i]``: the subset Meshcat's
    messages use (ext types come back as bytes)."""
    b = data[i]
    i += 1
    if b <= 0x7F:
        return b, i
    if b >= 0xE0:
        return b - 0x100, i
    if 0x80 <= b <= 0x8F:
        return _unpack_map(data, i, b & 0x0F)
    if 0x90 <= b <= 0x9F:
        return _unpack_array(data, i, b & 0x0F)
    if 0xA0 <= b <= 0xBF:
        n = b & 0x1F
        return data[i : i + n].decode(), i + n
    fixed = {0xC0: None, 0xC2: False, 0xC3: True}
    if b in fixed:
        return fixed[b], i
    numbers = {0xCA: ">f", 0xCB: ">d", 0xCC: ">B", 0xCD: ">H", 0xCE: ">I", 0xCF: ">Q"}
    numbers.update({0xD0: ">b", 0xD1: ">h", 0xD2: ">i", 0xD3: ">q"})
    if b in numbers:
        size = struct.calcsize(numbers[b])
        return struct.unpack(numbers[b], data[i : i + size])[0], i + size
    lengths = {0xC4: 1, 0xC5: 2, 0xC6: 4, 0xD9: 1, 0xDA: 2, 0xDB: 4}
    if b in lengths:
        k = lengths[b]
        n = int.from_bytes(data[i : i + k], "big")
        raw = data[i + k : i + k + n]
        return (raw.decode() if b >= 0xD9 else raw), i + k + n
    if b in (0xC7, 0xC8, 0xC9):  # ext 8/16/32: length, type, payload
        k = {0xC7: 1, 0xC8: 2, 0xC9: 4}[b]
        n = int.from_bytes(data[i : i + k], "big")
        return data[i + k + 1 : i + k + 1 + n], i + k + 1 + n
    if 0xD4 <= b <= 0xD8:  # fixext: type, 1..16 bytes
        n = 1 << (b - 0xD4)
        return data[i + 1 : i + 1 + n], i + 1 + n
    if b in (0xDC, 0xDD):
        k = 2 if b == 0xDC else 4
        return _unpack_array(data, i + k, int.from_bytes(data[i : i + k], "big"))
    if b in (0xDE, 0xDF):
        k = 2 if b == 0xDE else 4
        return _unpack_map(data, i + k, int.from_bytes(data[i : i + k], "big"))
    raise ValueError(f"msgpack byte 0x{b:02x} at {i - 1}")


def _unpack_array(data, i, n):
    out = []
    for _ in range(n):
        value, i = _unpack(data, i)
        out.append(value)
    return out, i


def _unpack_map(data, i, n):
    out = {}
    for _ in range(n):
        key, i = _unpack(data, i)
        out[key], i = _unpack(data, i)
    return out, i


def html_commands(html: str) -> list[dict]:
    """The Meshcat commands a StaticHtml page replays, decoded."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [_unpack(base64.b64decode(blob))[0] for blob in blobs]


def animation_tracks(html: str) -> dict[str, dict[str, list]]:
    """{path: {property: [(frame time [s], value), ...]}} of the page's animation."""
    (animation,) = [c for c in html_commands(html) if c["type"] == "set_animation"]
    tracks = {}
    for entry in animation["animations"]:
        clip = entry["clip"]
        for track in clip["tracks"]:
            keys = [(k["time"] / clip["fps"], k["value"]) for k in track["keys"]]
            tracks.setdefault(entry["path"], {})[track["name"].lstrip(".")] = keys
    return tracks


@pytest.fixture(scope="module")
def configs():
    return resolve(load_scenario("semi_autonomous_harvest"))


def test_collision_shapes_touch_when_a_self_collision_row_is_at_its_limit(configs):
    robot, controller = configs
    shapes = {s.name: s for s in safety_shapes(robot, controller)}
    d = controller.self_collision_min_distance
    radius = {n: s.shape.radius() for n, s in shapes.items() if hasattr(s.shape, "radius")}
    arm_points = {p for pair in robot.safety.pairs for p in pair.points}
    assert {f"collision_sphere_{p}" for p in arm_points} <= set(shapes)
    # Arm sphere + arm sphere, arm sphere + head sphere, arm sphere + torso capsule: each sum
    # is that pair's minimum distance.
    assert 2 * radius["collision_sphere_left_tool"] == pytest.approx(d.arm)
    assert radius["collision_sphere_left_tool"] + radius["collision_point_head"] == pytest.approx(
        d.head
    )
    torso = shapes["collision_segment_torso_axis"]
    assert radius["collision_sphere_right_elbow"] + torso.shape.radius() == pytest.approx(d.torso)
    # The capsule spans torso_bottom..torso_top (offsets ∓0.25 m on torso_box_frame).
    assert torso.shape.length() == pytest.approx(0.5)
    assert torso.frame == "torso_box_frame"


def test_the_wall_slab_lies_on_the_allowed_side_of_its_plane(configs):
    robot, controller = configs
    (wall,) = [s for s in safety_shapes(robot, controller) if s.name.startswith("virtual_wall")]
    assert wall.frame == "base_link"
    # Plane z = 0.40 m in B, normal +z: the slab spans 0.40 .. 0.40 + min distance.
    d = controller.virtual_wall_min_distance
    assert wall.shape.height() == pytest.approx(d)
    np.testing.assert_allclose(wall.X_FG.translation(), [0.0, 0.0, 0.40 + d / 2], atol=1e-12)
    np.testing.assert_allclose(wall.X_FG.rotation().col(2), [0.0, 0.0, 1.0], atol=1e-12)


def test_safety_geometry_is_illustration_only_and_moves_with_its_frame(configs):
    robot, _ = configs
    scenario = load_scenario("semi_autonomous_harvest")
    station = make_simulated_station(scenario, robot)
    plant, scene_graph = station.plant, station.scene_graph
    context = station.diagram.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    ids = {inspector.GetName(g): g for g in inspector.GetAllGeometryIds()}
    sphere = next(g for n, g in ids.items() if n.endswith("collision_sphere_left_tool"))
    wall = next(g for n, g in ids.items() if n.endswith("virtual_wall_base_top"))
    for g in (sphere, wall):
        assert inspector.GetIllustrationProperties(g) is not None
        assert inspector.GetPerceptionProperties(g) is None  # cameras do not see it
        assert inspector.GetProximityProperties(g) is None  # nothing collides with it
    plant_context = plant.GetMyContextFromRoot(context)
    tcp = plant.GetFrameByName("left_tcp", station.robot).CalcPoseInWorld(plant_context)
    np.testing.assert_allclose(query.GetPoseInWorld(sphere).translation(), tcp.translation())


def _marker_rig(meshcat, detections):
    builder = DiagramBuilder()
    markers = builder.AddSystem(RecordingMarkers(meshcat, 1 / FPS, detection_slots=2))
    X_desired = RigidTransform(RotationMatrix.MakeZRotation(0.3), [0.5, 0.2, 1.2])
    X_tcp = RigidTransform([0.4, -0.3, 1.1])
    wrenches = {"applied": [20.0, 0, 0, 0, 0, 0], "external": [0.5, 0, 0, 0, 0, 0]}
    for s in SIDES:
        for name, X in (("X_WE_desired", X_desired), ("X_WE_measured", X_tcp)):
            source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(X)))
            builder.Connect(source.get_output_port(), markers.GetInputPort(f"{name}_{s}"))
        for kind, w in wrenches.items():
            source = builder.AddSystem(ConstantVectorSource(np.array(w)))
            builder.Connect(source.get_output_port(), markers.GetInputPort(f"wrench_W_{kind}_{s}"))
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(detections)))
    builder.Connect(source.get_output_port(), markers.GetInputPort("detections"))
    return builder.Build(), X_desired, X_tcp


def test_markers_write_an_animation_frame_per_publish():
    meshcat = Meshcat()
    p = np.array([0.6, 0.1, 1.5])
    detections = [Detection("b0", p, p, 0.9, "head", 1, 0.0, True)]
    diagram, X_desired, X_tcp = _marker_rig(meshcat, detections)
    simulator = Simulator(diagram)
    meshcat.StartRecording(FPS, False)
    simulator.AdvanceTo(0.5)
    meshcat.StopRecording()
    meshcat.PublishRecording()
    tracks = animation_tracks(meshcat.StaticHtml())
    frames = int(round(0.5 * FPS)) + 1  # t = 0, 0.05, ..., 0.5

    desired = tracks[f"{MARKERS_PATH}/X_WE_desired_left"]
    assert len(desired["position"]) == frames
    np.testing.assert_allclose(desired["position"][-1][1], X_desired.translation())
    q = X_desired.rotation().ToQuaternion()
    np.testing.assert_allclose(desired["quaternion"][-1][1], [q.x(), q.y(), q.z(), q.w()])

    # 20 N along x: shown, 0.2 m long (0.01 m/N), from the TCP, its z axis along x.
    applied = f"{MARKERS_PATH}/force_applied_right"
    assert [v for _, v in tracks[applied]["visible"]] == [True] * frames
    np.testing.assert_allclose(tracks[applied]["position"][-1][1], X_tcp.translation())
    x, y, z, w = tracks[applied]["quaternion"][-1][1]
    R = RotationMatrix(Quaternion(w, x, y, z))
    np.testing.assert_allclose(R.col(2), [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tracks[f"{applied}/shaft"]["scale"][-1][1], [1.0, 1.0, 0.2])
    np.testing.assert_allclose(tracks[f"{applied}/head"]["position"][-1][1], [0.0, 0.0, 0.2])
    # 0.5 N: below the 1 N floor, hidden every frame.
    estimated = tracks[f"{MARKERS_PATH}/force_estimated_left"]["visible"]
    assert [v for _, v in estimated] == [False] * frames

    detected = tracks[f"{MARKERS_PATH}/detections/0"]
    assert [v for _, v in detected["visible"]] == [True] * frames
    np.testing.assert_allclose(detected["position"][-1][1], p)
    assert [v for _, v in tracks[f"{MARKERS_PATH}/detections/1"]["visible"]] == [False] * frames


def test_a_lab_run_recording_shows_the_push_and_the_safety_geometry(tmp_path):
    push = load_scenario("hand_guiding_validation").lab.pushes[0]
    duration = push.t_start + 0.5
    scenario = load_scenario("hand_guiding_validation", [f"duration={duration}"])
    folder = run(scenario, tmp_path, name="push")
    html = (folder / "recording.html").read_text()
    objects = {c["path"] for c in html_commands(html) if c["type"] == "set_object"}
    assert any(p.endswith(f"/collision_sphere_{push.side}_tool") for p in objects)
    assert any(p.endswith("/virtual_wall_base_top") for p in objects)
    tracks = animation_tracks(html)
    frames = tracks[f"{MARKERS_PATH}/X_WE_desired_{push.side}"]["position"]
    assert len(frames) >= duration * scenario.recording_fps
    shown = [t for t, v in tracks[f"{MARKERS_PATH}/force_applied_{push.side}"]["visible"] if v]
    assert shown and min(shown) == pytest.approx(push.t_start, abs=2 / scenario.recording_fps)
    robot_paths = [p for p in tracks if p.startswith("/drake/visualizer/canopies_robot/")]
    assert robot_paths  # the robot is animated alongside the markers
