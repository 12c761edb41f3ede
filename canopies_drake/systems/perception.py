"""A stand-in for the project partners' grape and peduncle detector (Section 4.2, Fig. 14).

The real detector (Coll-Ribes et al., 2023) segments bunches and peduncles in RGB-D images and
returns each peduncle's 3-D position with a confidence; the FSM treats a peduncle as found only
at confidence >= 0.9. This module renders the simulated cameras with Drake's VTK renderer and
reads the answer off the label and depth images, so occlusion by leaves, distance and the field
of view act on the result as they would on a real detector:

* bunch pixels carry the render label of the bunch's ``berries`` body, peduncle pixels the label
  of its ``peduncle`` body (MultibodyPlant labels each visual with its body's index);
* each labelled pixel (u, v) with depth z is back-projected through the pinhole intrinsics,
  p_C = z ((u − c_x)/f_x, (v − c_y)/f_y, 1), and re-expressed in W with the camera pose X_WC;
* the bunch point is the centroid of the visible berry surface, moved 2/3 of the berry radius
  along the mean ray (the depth of a sphere's centre behind the mean of its visible surface), so
  it approximates the berries' centre; the peduncle point is the centroid of the visible
  peduncle surface moved π r / 4 along the mean ray (cylinder axis behind its visible surface),
  which for a fully visible peduncle is the grasp/cut point G halfway down it;
* confidence is a function of the peduncle's *visible fraction* f, the visible peduncle pixels
  over the pixels the same peduncle would cover unoccluded (:func:`visible_fraction`):

      confidence = clip((f − f_0) / (f_1 − f_0), 0, 1)      (f_0, f_1: visible_fraction_zero, _full)

  a ramp with breakpoints f_0 = 0.3 (a stem that is 30 % visible or less gives no confidence:
  too little of it to place the cut) and f_1 = 0.9 (90 % or more: certain); the 0.9 threshold
  of the FSM is then f >= 0.84, and a half-hidden stem scores 1/3.

  The unoccluded pixels are counted on the pixel grid, not taken as an area: the stem is a
  vertical cylinder (radius r = 6 mm, length L = 6 cm) a few pixels wide (~4–9 px at 1.5–0.4 m),
  and its edges run along pixel columns, so the rounding of each edge does not average out
  down the rows: an unoccluded stem W px wide covers ⌊W⌋ or ⌈W⌉ pixels in every row, 1 ± 1/W
  of its area (0.84–1.1 for W ≈ 6), depending only on where its edges fall between pixel
  centres. That, not the berries (they hide ~1 % at the stem's foot) nor the area model (the
  analytic area matches the rendered silhouette), is why the former confidence, pixels over the
  analytic area (:func:`expected_peduncle_pixels`), read 0.84–0.91 for fully visible stems.
  The count here is the number of pixel centres inside the analytic silhouette (the convex hull
  of the projected end circles of the cylinder on the estimated axis) placed with its centroid
  on the centroid of the visible pixels: the visible pixels carry the sub-pixel phase, and for a
  shape symmetric about its centre the count of centres it covers has the parity of the count
  placed there, so an unoccluded stem gets f = 1 up to a pixel row (±3 %) whatever its phase.
  Leaves, other bunches, the berries below and the image border all remove label pixels (the
  expected count is not clipped to the image), so they all lower f; a peduncle with no visible
  pixel has confidence 0 and no position.

Only the requested camera's images are evaluated, once per request, so rendering is paid only
then: label + depth + detection take ~30 ms at 640x480 and ~7 ms at 424x240 on two cores
(the very first render of a process ~0.1 s more, for VTK's set-up). The analytic expected area
assumes the peduncle hangs vertically (z of W), as the scene's bunches do.

The scripted detector (:class:`ScriptedPerception`) stands for this one: its default
confidences, 0.97 for a peduncle in view and 0.3 for one behind a leaf, sit in the bands the
rendered detector gives (>= 0.95 for a fully visible stem, < 0.5 for a mostly hidden one); a
bunch whose leaf hides it only from the head (``occlusion: head``) is occluded for the head
camera and in view for the wrist cameras.

Every random draw (misses, pixel and depth noise) comes from a generator seeded with
(``config.seed``, request id), so a run is reproducible from its context alone.
"""

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    FrameId,
    FramePoseVector,
    GeometryFrame,
    GeometryInstance,
    MakeRenderEngineVtk,
    RenderEngineVtkParams,
    Role,
    SceneGraph,
)
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.sensors import (
    CameraConfig,
    CameraInfo,
    ImageDepth32F,
    ImageLabel16I,
    RgbdSensor,
)

from canopies_drake.bunch_geometry import BERRY_RADII, P_PG, PEDUNCLE_LENGTH, PEDUNCLE_RADIUS
from canopies_drake.perception_config import CAMERAS, PerceptionConfig, check_camera
from canopies_drake.systems import SharedWhenCopied

__all__ = [
    "CAMERA_FRAMES",
    "BunchLabels",
    "Detection",
    "Perception",
    "PerceptionRequest",
    "RenderScene",
    "ScriptedBunch",
    "ScriptedPerception",
    "add_cameras",
    "add_perception",
    "aim_head_camera",
    "bunch_labels",
    "camera_info",
    "connect_cameras",
    "detect_bunches",
    "confidence_of_fraction",
    "expected_peduncle_pixels",
    "grasp_point_above",
    "peduncle_silhouette",
    "visible_fraction",
]

#: The robot model's optical frame of each camera (z forward, x right, y down).
CAMERA_FRAMES = {
    "head": "head_camera_optical",
    "left_wrist": "left_wrist_camera_optical",
    "right_wrist": "right_wrist_camera_optical",
}
_BERRY_RADIUS = BERRY_RADII[0]
#: Tolerance on "latency has elapsed" against the float sum of update periods.
_TIME_EPS = 1e-9


# --- Messages ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PerceptionRequest:
    """Asks for one detection run on ``camera``; a run starts whenever the id changes (ids > 0)."""

    request_id: int
    camera: str

    def __post_init__(self):
        check_camera(self.camera)
        if int(self.request_id) != self.request_id or self.request_id <= 0:
            raise ValueError(f"request_id: expected a positive integer, got {self.request_id!r}")


def _frozen_point(p) -> np.ndarray | None:
    if p is None:
        return None
    p = np.array(p, dtype=float).reshape(3)
    p.setflags(write=False)
    return p


@dataclass(frozen=True, eq=False)
class Detection:
    """One detected bunch, in W [m].

    ``p_W_peduncle`` is the estimated grasp/cut point (None when no peduncle pixel is visible);
    ``confidence`` in [0, 1]; ``peduncle_found`` is confidence >= the configured threshold.
    ``time`` is when the images were taken [s] (the detections are published ``latency`` later).
    """

    bunch: str
    p_W_bunch: np.ndarray
    p_W_peduncle: np.ndarray | None
    confidence: float
    camera: str
    request_id: int
    time: float
    peduncle_found: bool

    def __post_init__(self):
        object.__setattr__(self, "p_W_bunch", _frozen_point(self.p_W_bunch))
        object.__setattr__(self, "p_W_peduncle", _frozen_point(self.p_W_peduncle))

    def __eq__(self, other):
        if not isinstance(other, Detection):
            return NotImplemented
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None


@dataclass(frozen=True)
class BunchLabels:
    """The render labels (ints) of one bunch's peduncle and berries bodies."""

    peduncle: int
    berries: int


# --- Cameras -------------------------------------------------------------------------------------


def camera_info(config: CameraConfig) -> CameraInfo:
    """The intrinsics of the images of Drake's camera ``config`` (those its depth and label
    images are rendered with, ``CameraConfig.MakeCameras``)."""
    _, depth = config.MakeCameras()
    return depth.core().intrinsics()


def add_cameras(
    builder: DiagramBuilder, station, config: PerceptionConfig | None = None
) -> dict[str, RgbdSensor]:
    """Adds a render-only SceneGraph with a VTK renderer and an RgbdSensor per camera to
    ``builder``.

    ``station`` (a :class:`canopies_drake.station.sim_station.Station`) must already be in
    ``builder``. The renderer lives in its own SceneGraph (:class:`RenderScene`), not in the
    station's: a SceneGraph moves every renderer's geometry to the new poses at each pose update,
    which in the station happens at every plant step for contact, while the cameras render only
    on request. Each sensor B is welded to its optical frame's body at the frame's fixed pose
    (so X_WB = X_WC). Returns {camera: sensor}, named ``camera_{camera}`` in the builder.
    """
    config = config or PerceptionConfig()
    config.validate()
    if station.diagram not in builder.GetSystems():
        raise ValueError("add_cameras: add station.diagram to the builder first")
    plant = station.plant
    camera_frames = {n: plant.GetFrameByName(CAMERA_FRAMES[n], station.robot) for n in CAMERAS}
    renderers = sorted({config.camera(n).renderer_name for n in CAMERAS})
    scene = builder.AddNamedSystem(
        "render_scene", RenderScene(station, renderers, [f.body() for f in camera_frames.values()])
    )
    builder.Connect(station.diagram.GetOutputPort("body_poses"), scene.GetInputPort("body_poses"))
    sensors = {}
    for name, frame in camera_frames.items():
        color, depth = config.camera(name).MakeCameras()
        sensor = builder.AddNamedSystem(
            f"camera_{name}",
            RgbdSensor(scene.frame_id(frame.body()), frame.GetFixedPoseInBodyFrame(), color, depth),
        )
        builder.Connect(scene.GetOutputPort("query_object"), sensor.query_object_input_port())
        sensors[name] = sensor
    return sensors


class RenderScene(Diagram):
    """A render-only copy of the station's perception geometry, posed from its plant.

    .. code-block:: yaml

        name: render_scene
        input_ports:
        - body_poses      # the station plant's X_WB per BodyIndex
        output_ports:
        - query_object    # of a SceneGraph that holds a VTK renderer per ``renderer_names``

    Every geometry with the perception role in the station's SceneGraph is registered again,
    same shape, pose in its body frame and perception properties (so the same render labels),
    on one frame per body (anchored ones anchored), and a frame for each body of ``bodies``
    too (the cameras'). The frames' poses X_WB come from ``body_poses``, and they and the
    renderer's geometry are updated only when something evaluates ``query_object``: when a
    camera renders.
    """

    def __init__(self, station, renderer_names=("vtk",), bodies=()):
        super().__init__()
        plant, inspector = station.plant, station.scene_graph.model_inspector()
        builder = DiagramBuilder()
        scene_graph = builder.AddNamedSystem("scene_graph", SceneGraph())
        for renderer_name in renderer_names:
            scene_graph.AddRenderer(renderer_name, MakeRenderEngineVtk(RenderEngineVtkParams()))
        source = scene_graph.RegisterSource("render_scene")
        world = inspector.world_frame_id()
        self._frames = {}

        def frame_of(body) -> FrameId:
            if body.index() not in self._frames:
                frame = GeometryFrame(str(body.scoped_name()))
                self._frames[body.index()] = scene_graph.RegisterFrame(source, frame)
            return self._frames[body.index()]

        for geometry in inspector.GetAllGeometryIds(Role.kPerception):
            instance = GeometryInstance(
                inspector.GetPoseInFrame(geometry),
                inspector.GetShape(geometry),
                inspector.GetName(geometry),
            )
            instance.set_perception_properties(inspector.GetPerceptionProperties(geometry))
            frame = inspector.GetFrameId(geometry)
            if frame == world:
                scene_graph.RegisterAnchoredGeometry(source, instance)
            else:
                scene_graph.RegisterGeometry(
                    source, frame_of(plant.GetBodyFromFrameId(frame)), instance
                )
        for body in bodies:
            frame_of(body)
        poses = builder.AddNamedSystem("frame_poses", _FramePoses(dict(self._frames)))
        builder.Connect(poses.get_output_port(), scene_graph.get_source_pose_port(source))
        builder.ExportInput(poses.get_input_port(), "body_poses")
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        builder.BuildInto(self)

    def frame_id(self, body) -> FrameId:
        """The render scene's frame of the station plant's ``body`` (X_WF = X_WB)."""
        return self._frames[body.index()]


class _FramePoses(LeafSystem):
    """body_poses (X_WB per BodyIndex) → the FramePoseVector of the frames {BodyIndex: FrameId}."""

    def __init__(self, frames: dict):
        super().__init__()
        self._frames = list(frames.items())
        self._body_poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()])
        )
        self.DeclareAbstractOutputPort(
            "geometry_pose", lambda: AbstractValue.Make(FramePoseVector()), self._calc
        )

    def _calc(self, context, output):
        X_WB = self._body_poses.Eval(context)
        poses = output.get_mutable_value()
        poses.clear()
        for body, frame in self._frames:
            poses.set_value(frame, X_WB[body])


def connect_cameras(builder: DiagramBuilder, sensors: dict[str, RgbdSensor], perception) -> None:
    """Wires each sensor's label and depth images and pose into ``perception``'s inputs."""
    for name, sensor in sensors.items():
        builder.Connect(
            sensor.label_image_output_port(), perception.GetInputPort(f"label_image_{name}")
        )
        builder.Connect(
            sensor.depth_image_32F_output_port(), perception.GetInputPort(f"depth_image_{name}")
        )
        builder.Connect(
            sensor.body_pose_in_world_output_port(), perception.GetInputPort(f"X_WC_{name}")
        )


def bunch_labels(station) -> dict[str, BunchLabels]:
    """The render labels SceneGraph holds for each bunch's peduncle and berries visuals."""
    plant, inspector = station.plant, station.scene_graph.model_inspector()

    def label(body) -> int:
        (geometry,) = plant.GetVisualGeometriesForBody(body)
        properties = inspector.GetPerceptionProperties(geometry)
        return int(properties.GetProperty("label", "id"))

    return {
        b.config.name: BunchLabels(
            peduncle=label(plant.GetBodyByName("peduncle", b.model_instance)),
            berries=label(plant.GetBodyByName("berries", b.model_instance)),
        )
        for b in station.bunches
    }


def add_perception(
    builder: DiagramBuilder, station, config: PerceptionConfig | None = None
) -> tuple["Perception", dict[str, RgbdSensor]]:
    """:func:`add_cameras`, a :class:`Perception` for the station's bunches, and the wiring."""
    config = config or PerceptionConfig()
    sensors = add_cameras(builder, station, config)
    perception = builder.AddNamedSystem("perception", Perception(bunch_labels(station), config))
    connect_cameras(builder, sensors, perception)
    return perception, sensors


def aim_head_camera(plant, plant_context, robot_instance, p_W, iterations: int = 8) -> np.ndarray:
    """Head [pan, tilt] (rad, within the joint limits) whose optical axis points at ``p_W``.

    Starts from the context's head angles and corrects pan by the target's bearing right of the
    axis and tilt by its bearing below it; the pan/tilt offsets of the camera make this a short
    fixed-point iteration. ``plant_context`` is not modified.
    """
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, plant.GetPositions(plant_context))
    joints = [plant.GetJointByName(n, robot_instance) for n in ("head_pan", "head_tilt")]
    frame = plant.GetFrameByName(CAMERA_FRAMES["head"], robot_instance)
    q = np.array([j.get_angle(context) for j in joints])
    lower = np.array([j.position_lower_limits()[0] for j in joints])
    upper = np.array([j.position_upper_limits()[0] for j in joints])
    for _ in range(iterations):
        for j, angle in zip(joints, q, strict=True):
            j.set_angle(context, angle)
        x, y, z = frame.CalcPoseInWorld(context).inverse() @ np.asarray(p_W, float)
        # Positive pan turns the camera left (−x_C); positive tilt pitches it down (+y_C).
        q = np.clip(q + [-math.atan2(x, z), math.atan2(y, z)], lower, upper)
    return q


# --- The detector core (numpy only) --------------------------------------------------------------


def expected_peduncle_pixels(info: CameraInfo, p_C, axis_C, radius=PEDUNCLE_RADIUS, length=None):
    """Image area [px] of an unoccluded cylinder (axis centre p_C, unit axis axis_C, in C).

    n = f_x f_y A_perp d / z³ with A_perp = 2 r L sin θ + π r² |cos θ|, θ between ray and axis:
    the mean, over sub-pixel placements, of the pixels it covers (:func:`visible_fraction`
    counts them at the actual placement instead).
    """
    length = PEDUNCLE_LENGTH if length is None else length
    p_C = np.asarray(p_C, float)
    d, z = np.linalg.norm(p_C), p_C[2]
    if z <= 0.0:
        return 0.0
    cos_t = abs(float(np.dot(p_C / d, axis_C)))
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t**2))
    area = 2 * radius * length * sin_t + math.pi * radius**2 * cos_t
    return info.focal_x() * info.focal_y() * area * d / z**3


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Vertices (k x 2, counter-clockwise in (u, v)) of the convex hull of ``points`` (n x 2)."""
    pts = points[np.lexsort((points[:, 1], points[:, 0]))]

    def chain(seq):
        out = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 0:
                    break
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(chain(pts) + chain(pts[::-1]))


def peduncle_silhouette(
    info: CameraInfo, p_C, axis_C, radius=PEDUNCLE_RADIUS, length=None, samples: int = 48
) -> np.ndarray | None:
    """The image outline (k x 2 pixel coordinates (u, v), convex, counter-clockwise) of a
    cylinder with axis centre ``p_C`` and unit axis ``axis_C`` (in C): the convex hull of its
    two end circles, ``samples`` points each, projected through the intrinsics. None when part
    of it is not in front of the camera (z <= 1 mm)."""
    length = PEDUNCLE_LENGTH if length is None else length
    axis = np.asarray(axis_C, float)
    axis = axis / np.linalg.norm(axis)
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    rim = radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    ends = np.asarray(p_C, float) + np.array([-0.5, 0.5])[:, None] * length * axis
    points = (ends[:, None, :] + rim[None, :, :]).reshape(-1, 3)
    if points[:, 2].min() <= 1e-3:
        return None
    u = info.focal_x() * points[:, 0] / points[:, 2] + info.center_x()
    v = info.focal_y() * points[:, 1] / points[:, 2] + info.center_y()
    return _convex_hull(np.column_stack((u, v)))


def _row_spans(polygon: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The convex ``polygon``'s (k x 2) extent [lo, hi] in u along each row v of ``rows``
    (inf, -inf where a row misses it). A horizontal edge needs no term of its own: its end
    points are the neighbouring edges'."""
    lo, hi = np.full(len(rows), np.inf), np.full(len(rows), -np.inf)
    for (au, av), (bu, bv) in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        if av == bv:
            continue
        inside = (rows >= min(av, bv)) & (rows <= max(av, bv))
        u = au + (rows[inside] - av) * (bu - au) / (bv - av)
        lo[inside] = np.minimum(lo[inside], u)
        hi[inside] = np.maximum(hi[inside], u)
    return lo, hi


def visible_fraction(info: CameraInfo, u, v, p_C, axis_C) -> float:
    """Visible peduncle pixels (columns ``u``, rows ``v``) over those pixels plus the ones
    missing from the outline of the unoccluded peduncle, counted on the pixel grid (0 with no
    pixel).

    The outline is :func:`peduncle_silhouette` on the estimated axis centre ``p_C`` (in C,
    axis ``axis_C``), its extent along the stem centred on that of the visible pixels. Row by
    row along the stem (image rows for the head camera; columns for the wrist cameras, which
    are rolled 90°), the outline is w px wide; an unoccluded row covers ⌊w⌋ or ⌈w⌉ pixels,
    so a row whose visible pixels number c with |c − w| < 1 is complete, and any other row
    (c = 0 included) misses w − c. The module docstring says why a pixel count, not an area.
    """
    u, v = np.asarray(u, float), np.asarray(v, float)
    if len(u) == 0:
        return 0.0
    polygon = peduncle_silhouette(info, p_C, axis_C)
    if polygon is None:
        expected = expected_peduncle_pixels(info, p_C, axis_C)
        return len(u) / expected if expected > 0 else 0.0
    if np.ptp(polygon[:, 0]) > np.ptp(polygon[:, 1]):  # the stem runs across the image
        polygon, u, v = polygon[:, ::-1], v, u
    shift = (v.min() + v.max()) / 2 - (polygon[:, 1].min() + polygon[:, 1].max()) / 2
    polygon = polygon + [0.0, shift]
    rows = np.arange(math.ceil(polygon[:, 1].min()), math.floor(polygon[:, 1].max()) + 1)
    lo, hi = _row_spans(polygon, rows.astype(float))
    width = np.where(np.isfinite(lo), hi - lo, 0.0)
    row = (v - rows[0]).astype(int)
    inside = (row >= 0) & (row < len(rows))
    counts = np.bincount(row[inside], minlength=len(rows)).astype(float)
    missing = np.where(np.abs(counts - width) < 1.0, 0.0, np.maximum(width - counts, 0.0))
    return len(u) / (len(u) + missing.sum())


def confidence_of_fraction(fraction: float, config: PerceptionConfig) -> float:
    """The detector's confidence for a peduncle of which ``fraction`` is visible: 0 up to
    ``config.visible_fraction_zero``, rising linearly to 1 at ``visible_fraction_full``."""
    lo, hi = config.visible_fraction_zero, config.visible_fraction_full
    return float(min(1.0, max(0.0, (fraction - lo) / (hi - lo))))


def _back_project(info: CameraInfo, u, v, z) -> np.ndarray:
    """Points in C (n x 3) of pixel columns u, rows v and depths z."""
    x = (u - info.center_x()) * z / info.focal_x()
    y = (v - info.center_y()) * z / info.focal_y()
    return np.column_stack([x, y, z])


def _noisy(info: CameraInfo, p_C, noise, config: PerceptionConfig) -> np.ndarray:
    """p_C with its image coordinates and depth perturbed by the standard normals ``noise``."""
    x, y, z = p_C
    u = info.focal_x() * x / z + info.center_x() + config.pixel_noise_std * noise[0]
    v = info.focal_y() * y / z + info.center_y() + config.pixel_noise_std * noise[1]
    return _back_project(info, u, v, z + config.depth_noise_std * noise[2])[0]


def _surface_to_centre(points_C: np.ndarray, offset: float) -> np.ndarray:
    """Mean of visible surface points moved ``offset`` further along the mean ray."""
    mean = points_C.mean(axis=0)
    return mean + offset * mean / np.linalg.norm(mean)


def detect_bunches(
    label: np.ndarray,
    depth: np.ndarray,
    X_WC: RigidTransform,
    info: CameraInfo,
    labels: dict[str, BunchLabels],
    config: PerceptionConfig,
    *,
    camera: str,
    request_id: int,
    time: float,
) -> list[Detection]:
    """Detections (sorted by bunch name) in one label image and depth image (both h x w).

    Pure function of its arguments; the noise and misses are drawn from
    ``default_rng([config.seed, request_id])``, three standard normals per point and one
    uniform per bunch, in bunch-name order, whether or not a bunch is visible.
    """
    label = np.asarray(label).reshape(info.height(), info.width())
    depth = np.asarray(depth, dtype=float).reshape(info.height(), info.width())
    valid = np.isfinite(depth) & (depth > 0.0)
    R_WC = X_WC.rotation().matrix()
    axis_C = R_WC.T @ np.array([0.0, 0.0, 1.0])
    rng = np.random.default_rng([config.seed, request_id])
    detections = []
    for name in sorted(labels):
        miss = rng.uniform() < config.miss_probability
        noise = rng.standard_normal((2, 3))
        v_b, u_b = np.nonzero((label == labels[name].berries) & valid)
        if miss or len(u_b) < config.min_bunch_pixels:
            continue
        berries_C = _back_project(info, u_b, v_b, depth[v_b, u_b])
        p_C_bunch = _surface_to_centre(berries_C, 2 * _BERRY_RADIUS / 3)
        v_p, u_p = np.nonzero((label == labels[name].peduncle) & valid)
        p_W_peduncle, confidence = None, 0.0
        if len(u_p) > 0:
            stem_C = _back_project(info, u_p, v_p, depth[v_p, u_p])
            p_C_stem = _surface_to_centre(stem_C, math.pi * PEDUNCLE_RADIUS / 4)
            fraction = visible_fraction(info, u_p, v_p, p_C_stem, axis_C)
            confidence = confidence_of_fraction(fraction, config)
            p_W_peduncle = X_WC @ _noisy(info, p_C_stem, noise[1], config)
        detections.append(
            Detection(
                bunch=name,
                p_W_bunch=X_WC @ _noisy(info, p_C_bunch, noise[0], config),
                p_W_peduncle=p_W_peduncle,
                confidence=confidence,
                camera=camera,
                request_id=request_id,
                time=time,
                peduncle_found=confidence >= config.confidence_threshold,
            )
        )
    return detections


# --- Systems -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _State(SharedWhenCopied):
    """The request/latency pipeline: last request taken, the run in flight, the published one.

    Replaced, never mutated, and its detections are frozen (read-only arrays), so a copy is the
    state itself: that spares Drake a deep copy of every detection at every plant step (the
    simulator copies the whole state for the plant's unrestricted update)."""

    last_request_id: int = 0
    pending: tuple = ()
    pending_id: int = 0
    release_time: float = math.inf
    published: tuple = ()
    published_id: int = 0


class _RequestPipeline(LeafSystem):
    """Shared ports and state: take a request, run ``_detect`` once, publish after the latency."""

    def __init__(self, config: PerceptionConfig):
        super().__init__()
        config.validate()
        self._config = config
        self._request = self.DeclareAbstractInputPort(
            "perception_request", AbstractValue.Make(PerceptionRequest(1, "head"))
        )
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(_State()))
        ticket = {self.abstract_state_ticket(self._state_index)}
        self.DeclareAbstractOutputPort(
            "detections", lambda: AbstractValue.Make([]), self._calc_detections, ticket
        )
        self.DeclareVectorOutputPort(
            "detections_request_id", 1, self._calc_request_id, prerequisites_of_calc=ticket
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._update)

    @property
    def config(self) -> PerceptionConfig:
        return self._config

    def _detect(self, context, request: PerceptionRequest) -> list[Detection]:
        raise NotImplementedError

    def _update(self, context, state):
        s = context.get_abstract_state(self._state_index).get_value()
        t = context.get_time()
        if self._request.HasValue(context):
            request = self._request.Eval(context)
            if request.request_id != s.last_request_id:
                # A newer request supersedes a run still in flight.
                s = dataclasses.replace(
                    s,
                    last_request_id=request.request_id,
                    pending=tuple(self._detect(context, request)),
                    pending_id=request.request_id,
                    release_time=t + self._config.latency,
                )
        if s.pending_id and t >= s.release_time - _TIME_EPS:
            s = dataclasses.replace(
                s,
                pending=(),
                pending_id=0,
                release_time=math.inf,
                published=s.pending,
                published_id=s.pending_id,
            )
        state.get_mutable_abstract_state(self._state_index).set_value(s)

    def _calc_detections(self, context, output):
        s = context.get_abstract_state(self._state_index).get_value()
        output.set_value(list(s.published))

    def _calc_request_id(self, context, output):
        s = context.get_abstract_state(self._state_index).get_value()
        output.SetAtIndex(0, s.published_id)


class Perception(_RequestPipeline):
    """Detects bunches and peduncles in the rendered images of the requested camera.

    .. code-block:: yaml

        name: perception
        input_ports:
        - perception_request          # abstract PerceptionRequest
        - label_image_head            # ImageLabel16I, from the camera's RgbdSensor
        - depth_image_head            # ImageDepth32F [m]
        - X_WC_head                   # RigidTransform, the sensor's body_pose_in_world
        - label_image_left_wrist
        - depth_image_left_wrist
        - X_WC_left_wrist
        - label_image_right_wrist
        - depth_image_right_wrist
        - X_WC_right_wrist
        output_ports:
        - detections                  # abstract list[Detection] of the last published request
        - detections_request_id       # 1: its request id, 0 before the first

    Every ``config.period`` s it checks ``perception_request``; on a new id it evaluates that
    camera's images (the only time they are rendered), runs :func:`detect_bunches` and publishes
    the result at the first check ``config.latency`` s or more later. The outputs depend on the
    state only. ``labels`` maps bunch names to their render labels (:func:`bunch_labels`).
    """

    def __init__(self, labels: dict[str, BunchLabels], config: PerceptionConfig | None = None):
        config = config or PerceptionConfig()
        super().__init__(config)
        self._labels = dict(labels)
        self._info = {name: camera_info(config.camera(name)) for name in CAMERAS}
        self._images = {
            name: (
                self.DeclareAbstractInputPort(
                    f"label_image_{name}", AbstractValue.Make(ImageLabel16I())
                ),
                self.DeclareAbstractInputPort(
                    f"depth_image_{name}", AbstractValue.Make(ImageDepth32F())
                ),
                self.DeclareAbstractInputPort(f"X_WC_{name}", AbstractValue.Make(RigidTransform())),
            )
            for name in CAMERAS
        }

    def _detect(self, context, request: PerceptionRequest) -> list[Detection]:
        ports = self._images[request.camera]
        if not all(port.HasValue(context) for port in ports):
            raise RuntimeError(f"perception: camera {request.camera!r} requested, not connected")
        label, depth, X_WC = (port.Eval(context) for port in ports)
        info = self._info[request.camera]
        if (label.width(), label.height()) != (info.width(), info.height()):
            raise RuntimeError(
                f"perception: {request.camera} image is {label.width()}x{label.height()}, "
                f"config says {info.width()}x{info.height()}"
            )
        return detect_bunches(
            label.data[:, :, 0],
            depth.data[:, :, 0],
            X_WC,
            info,
            self._labels,
            self._config,
            camera=request.camera,
            request_id=request.request_id,
            time=context.get_time(),
        )


@dataclass(frozen=True)
class ScriptedBunch:
    """What the scripted detector reports for one bunch: peduncle point G (W, m), confidence,
    and the bunch point (default: the berries' centre below G in the vineyard's geometry)."""

    p_W_peduncle: tuple | None
    confidence: float
    p_W_bunch: tuple | None = None

    def __post_init__(self):
        if self.p_W_peduncle is None and self.p_W_bunch is None:
            raise ValueError("ScriptedBunch: give p_W_bunch when p_W_peduncle is None")
        if not 0.0 <= self.confidence <= 1.0:
            raise ValueError(f"ScriptedBunch.confidence: expected 0..1, got {self.confidence}")


#: G is halfway down the peduncle; the berries' centre is a further L/2 + c below it.
_G_ABOVE_BERRIES = np.array([0.0, 0.0, PEDUNCLE_LENGTH / 2 + BERRY_RADII[2]])


def _berries_below(p_W_peduncle) -> np.ndarray:
    return np.asarray(p_W_peduncle, float) - _G_ABOVE_BERRIES


def grasp_point_above(p_W_bunch) -> np.ndarray:
    """Where the grasp/cut point G of a bunch whose berries' centre is ``p_W_bunch`` (W, m)
    is, in the vineyard's geometry (the peduncle hangs straight above the berries)."""
    return np.asarray(p_W_bunch, float) + _G_ABOVE_BERRIES


class ScriptedPerception(_RequestPipeline):
    """Returns a scripted table instead of rendering: fast, exact and deterministic, for tests.

    .. code-block:: yaml

        name: scripted_perception
        input_ports:
        - perception_request          # abstract PerceptionRequest
        output_ports:
        - detections                  # abstract list[Detection]
        - detections_request_id       # 1

    ``table`` is {camera: {bunch: ScriptedBunch or (p_W_peduncle, confidence)}}; a camera or
    bunch missing from it sees nothing. The request/latency timing is :class:`Perception`'s;
    the noise and miss settings of ``config`` are not applied (the table is the result).
    """

    def __init__(self, table: dict, config: PerceptionConfig | None = None):
        config = config or PerceptionConfig()
        super().__init__(config)
        self._table = {}
        for camera, bunches in table.items():
            check_camera(camera)
            self._table[camera] = {
                name: entry if isinstance(entry, ScriptedBunch) else ScriptedBunch(*entry)
                for name, entry in bunches.items()
            }

    @classmethod
    def from_bunches(
        cls,
        bunches,
        config: PerceptionConfig | None = None,
        *,
        visible_confidence: float | None = None,
        occluded_confidence: float | None = None,
        cameras=CAMERAS,
    ) -> "ScriptedPerception":
        """Every camera sees every bunch (``BunchConfig``s) at its true grasp point; an
        ``occluded`` bunch's peduncle gets ``occluded_confidence`` from the cameras it is
        hidden from (every camera, or the head only for ``hidden_from: head``), the others
        ``visible_confidence`` (by default the config's ``scripted_occluded_confidence`` and
        ``scripted_visible_confidence``)."""
        config = config or PerceptionConfig()
        if visible_confidence is None:
            visible_confidence = config.scripted_visible_confidence
        if occluded_confidence is None:
            occluded_confidence = config.scripted_occluded_confidence

        def hidden(b, camera) -> bool:
            return b.occluded and (b.hidden_from == "all" or camera == "head")

        table = {
            camera: {
                b.name: ScriptedBunch(
                    tuple(np.add(b.peduncle_top, P_PG)),
                    occluded_confidence if hidden(b, camera) else visible_confidence,
                )
                for b in bunches
            }
            for camera in cameras
        }
        return cls(table, config)

    def _detect(self, context, request: PerceptionRequest) -> list[Detection]:
        rows = self._table.get(request.camera, {})
        threshold = self._config.confidence_threshold
        return [
            Detection(
                bunch=name,
                p_W_bunch=(_berries_below(e.p_W_peduncle) if e.p_W_bunch is None else e.p_W_bunch),
                p_W_peduncle=e.p_W_peduncle,
                confidence=float(e.confidence),
                camera=request.camera,
                request_id=request.request_id,
                time=context.get_time(),
                peduncle_found=e.confidence >= threshold,
            )
            for name, e in sorted(rows.items())
        ]
