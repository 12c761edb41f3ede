"""What the Meshcat recording shows beyond the plant's own visuals: the safety tasks' geometry
(virtual walls, collision spheres) and the controller's signals (desired tool poses, detected
peduncles, forces on the tools).

Two mechanisms, chosen by what moves:

* Geometry fixed on a robot frame (walls, collision spheres) is registered on the plant as
  illustration-only geometry (:func:`register_safety_geometry`, before ``Finalize``), so the
  station's :class:`~pydrake.geometry.MeshcatVisualizer` draws and records it with the robot at
  no extra cost, and cameras (perception role) and contact (proximity role) never see it.
* Signals (:class:`RecordingMarkers`) are drawn under ``/drake/markers`` by a periodic publish
  at the recording rate; every ``Meshcat.SetTransform``/``SetProperty`` carries the context's
  time as ``time_in_recording``, so the same call updates a live browser and, while the
  visualizer records, writes the animation frame (the visualizer's own recording mechanism).

Colours (RGBA) are chosen apart from the robot's (grey base, orange left arm, blue right arm)
and the vineyard's (green leaves, purple berries, brown posts) so a screenshot can tell them
apart: :data:`WALL_RGBA` cyan, :data:`SPHERE_RGBA` yellow, :data:`DETECTION_RGBA` white,
:data:`APPLIED_FORCE_RGBA` red, :data:`ESTIMATED_FORCE_RGBA` magenta, desired-pose triads
x red, y green, z blue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Box,
    Capsule,
    Cylinder,
    GeometryInstance,
    IllustrationProperties,
    Meshcat,
    MeshcatCone,
    Rgba,
    Shape,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from canopies_drake.joint_order import SIDES
from canopies_drake.scenarios import ControllerConfig, RobotConfig
from canopies_drake.systems.perception import Detection

WALL_RGBA = Rgba(0.0, 0.8, 0.8, 0.35)
SPHERE_RGBA = Rgba(1.0, 0.85, 0.0, 0.3)
DETECTION_RGBA = Rgba(1.0, 1.0, 1.0, 1.0)
APPLIED_FORCE_RGBA = Rgba(0.9, 0.05, 0.05, 1.0)
ESTIMATED_FORCE_RGBA = Rgba(0.85, 0.1, 0.85, 1.0)
AXIS_RGBA = (Rgba(0.9, 0.1, 0.1, 1.0), Rgba(0.1, 0.8, 0.1, 1.0), Rgba(0.1, 0.2, 0.9, 1.0))

#: Meshcat path under which :class:`RecordingMarkers` draws.
MARKERS_PATH = "/drake/markers"


@dataclass(frozen=True)
class SafetyShape:
    """One shape to draw: ``shape`` at ``X_FG`` in the robot frame named ``frame``."""

    name: str
    frame: str
    X_FG: RigidTransform
    shape: Shape
    rgba: Rgba


def _plane_pose(plane, d_min: float) -> RigidTransform:
    """Pose in the wall's frame F of a slab of thickness ``d_min`` on the allowed side of the
    plane through ``plane``'s three points: z along the normal (p2 − p1) × (p3 − p1), centred
    over the foot of F's origin on the plane."""
    p1, p2, p3 = (np.asarray(p, float) for p in plane)
    n = np.cross(p2 - p1, p3 - p1)
    n /= np.linalg.norm(n)
    foot = n * float(n @ p1)  # F's origin projected on the plane n·(x − p1) = 0
    return RigidTransform(RotationMatrix.MakeFromOneVector(n, 2), foot + n * d_min / 2)


def safety_shapes(
    robot: RobotConfig, controller: ControllerConfig, wall_extent: float = 1.5
) -> list[SafetyShape]:
    """The safety tasks' geometry (Sections 5.1.2–5.1.3), in robot frames, sized so that a
    drawn overlap means a CBF at its limit:

    * each virtual wall: a ``wall_extent`` (m) square slab from the plane to
      ``virtual_wall_min_distance`` on the allowed side; a tracked point's centre stays out
      of it;
    * each point an arm's rows track (any ``pairs.points`` entry): a sphere of radius
      r = ``self_collision_min_distance.arm`` / 2, so two arms' spheres touch when an
      arm–arm row is at its limit;
    * each obstacle none of whose points is such a point (torso, head): its pair's minimum
      distance d less r — a sphere for a ``point``, a capsule for a ``segment`` whose ends
      share a frame, and for a ``box`` the box grown by d − r (square corners: slightly
      larger than the rounded set it stands for), so an arm sphere touches it at the limit.

    Segments between two arm points (the other arm's links) are left to those points'
    spheres: a rigid capsule cannot span two bodies.
    """
    safety = robot.safety
    thresholds = controller.self_collision_min_distance
    r = thresholds.arm / 2
    points = {p.name: p for p in safety.points}
    tracked = {name for pair in safety.pairs for name in pair.points}
    shapes = []
    for wall in safety.walls:
        d = controller.virtual_wall_min_distance
        X = _plane_pose(wall.plane, d)
        shapes.append(
            SafetyShape(
                f"virtual_wall_{wall.name}",
                wall.frame,
                X,
                Box(wall_extent, wall_extent, d),
                WALL_RGBA,
            )
        )
    for name in sorted(tracked):
        p = points[name]
        shapes.append(
            SafetyShape(
                f"collision_sphere_{name}",
                p.frame,
                RigidTransform(p.offset),
                Sphere(r),
                SPHERE_RGBA,
            )
        )
    for obstacle in safety.obstacles:
        if tracked.intersection(obstacle.points):
            continue
        d = max(
            (
                getattr(thresholds, pair.threshold)
                for pair in safety.pairs
                if pair.obstacle == obstacle.name
            ),
            default=None,
        )
        if d is None:  # no row uses it
            continue
        radius = d - r
        name = f"collision_{obstacle.kind}_{obstacle.name}"
        ends = [points[n] for n in obstacle.points]
        if obstacle.kind == "point":
            X = RigidTransform(ends[0].offset)
            shapes.append(SafetyShape(name, ends[0].frame, X, Sphere(radius), SPHERE_RGBA))
        elif obstacle.kind == "segment" and ends[0].frame == ends[1].frame:
            a, b = np.asarray(ends[0].offset, float), np.asarray(ends[1].offset, float)
            axis = b - a
            length = float(np.linalg.norm(axis))
            R = RotationMatrix.MakeFromOneVector(axis, 2) if length > 0 else RotationMatrix()
            X = RigidTransform(R, (a + b) / 2)
            shapes.append(SafetyShape(name, ends[0].frame, X, Capsule(radius, length), SPHERE_RGBA))
        elif obstacle.kind == "box":
            size = np.asarray(obstacle.size, float) + 2 * radius
            shapes.append(
                SafetyShape(name, obstacle.frame, RigidTransform(), Box(*size), SPHERE_RGBA)
            )
    return shapes


def register_safety_geometry(
    plant: MultibodyPlant, robot_instance, robot: RobotConfig, controller: ControllerConfig
) -> list:
    """Registers :func:`safety_shapes` on ``plant`` (before ``Finalize``) as illustration-only
    geometry on the bodies of their frames, so they move with the robot in Meshcat and its
    recordings; returns the GeometryIds."""
    ids = []
    for s in safety_shapes(robot, controller):
        frame = plant.GetFrameByName(s.frame, robot_instance)
        instance = GeometryInstance(frame.GetFixedPoseInBodyFrame() @ s.X_FG, s.shape, s.name)
        properties = IllustrationProperties()
        properties.AddProperty("phong", "diffuse", s.rgba)
        instance.set_illustration_properties(properties)
        ids.append(plant.RegisterVisualGeometry(frame.body(), instance))
    return ids


def _set_arrow_objects(meshcat: Meshcat, path: str, rgba: Rgba, radius: float, head: float):
    """An arrow along +z of ``path`` whose shaft ``path/shaft`` is 1 m long until scaled (its
    z scale is the length) and whose head ``path/head`` is placed at the shaft's end."""
    meshcat.SetObject(f"{path}/shaft/unit", Cylinder(radius, 1.0), rgba)
    meshcat.SetTransform(f"{path}/shaft/unit", RigidTransform([0.0, 0.0, 0.5]))
    meshcat.SetObject(f"{path}/head/cone", MeshcatCone(head, 2 * radius, 2 * radius), rgba)
    # MeshcatCone's apex is at its origin and it widens along +z: flip it to point along +z.
    meshcat.SetTransform(f"{path}/head/cone", RigidTransform(RotationMatrix.MakeXRotation(math.pi)))


class RecordingMarkers(LeafSystem):
    """Draws the desired tool poses, detected peduncles and forces on the tools in Meshcat,
    live and into the recording (see the module docstring).

    .. code-block:: yaml

        name: recording_markers
        input_ports:
        - X_WE_desired_left        # abstract RigidTransform: the trajectory generator's pose
        - X_WE_measured_left       # abstract RigidTransform: where force arrows start
        - wrench_W_applied_left    # 6: [f; τ] the operator applies at the TCP, in W (N, N·m)
        - wrench_W_external_left   # 6: the F/T filter's estimate of the same (N, N·m)
        - X_WE_desired_right
        - X_WE_measured_right
        - wrench_W_applied_right
        - wrench_W_external_right
        - detections               # abstract list[Detection] (optional)

    Every ``publish_period`` [s] (from t = 0; use the visualizer's, so frames coincide):

    * ``{MARKERS_PATH}/X_WE_desired_{side}``: a triad of ``axis_length`` (m) at the desired
      TCP pose (E = ``{side}_tcp``), axes x red, y green, z blue;
    * ``{MARKERS_PATH}/force_applied_{side}`` (red) and ``force_estimated_{side}`` (magenta):
      an arrow from the measured TCP along the force on the tool, ``force_scale`` m per N
      long, hidden below ``min_force`` (N) (the torque is not drawn);
    * ``{MARKERS_PATH}/detections/{i}``, i < ``detection_slots``: a white sphere at the i-th
      detection's ``p_W_peduncle`` (W, m), hidden when there is none.

    Unconnected inputs hide their markers. Nothing is computed for the simulation: no output.
    """

    def __init__(
        self,
        meshcat: Meshcat,
        publish_period: float,
        *,
        detection_slots: int = 0,
        force_scale: float = 0.01,
        min_force: float = 1.0,
        axis_length: float = 0.1,
    ):
        super().__init__()
        if not publish_period > 0:
            raise ValueError(f"publish_period must be positive [s], got {publish_period!r}")
        self._meshcat = meshcat
        self._force_scale = force_scale
        self._min_force = min_force
        self._axis_length = axis_length
        self._slots = int(detection_slots)
        self._desired, self._measured, self._forces = {}, {}, []
        for side in SIDES:
            self._desired[side] = self.DeclareAbstractInputPort(
                f"X_WE_desired_{side}", AbstractValue.Make(RigidTransform())
            )
            self._measured[side] = self.DeclareAbstractInputPort(
                f"X_WE_measured_{side}", AbstractValue.Make(RigidTransform())
            )
            for kind, marker in (("applied", "applied"), ("external", "estimated")):
                port = self.DeclareVectorInputPort(f"wrench_W_{kind}_{side}", 6)
                self._forces.append((port, self._measured[side], f"force_{marker}_{side}"))
        self._detections = self.DeclareAbstractInputPort(
            "detections",
            AbstractValue.Make([Detection("", np.zeros(3), None, 0.0, "", 0, 0.0, False)]),
        )
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._publish)

    def _initialize(self, context):
        """(Re)creates the marker objects, so a reused Meshcat starts clean."""
        m = self._meshcat
        m.Delete(MARKERS_PATH)
        L, radius = self._axis_length, self._axis_length / 20
        for side in SIDES:
            for axis, rgba in enumerate(AXIS_RGBA):
                path = f"{MARKERS_PATH}/X_WE_desired_{side}/{'xyz'[axis]}"
                m.SetObject(path, Cylinder(radius, L), rgba)
                p = np.zeros(3)
                p[axis] = L / 2
                # A Cylinder lies along its z: turn z onto the triad's axis.
                R = (
                    RotationMatrix.MakeYRotation(math.pi / 2),
                    RotationMatrix.MakeXRotation(-math.pi / 2),
                    RotationMatrix(),
                )[axis]
                m.SetTransform(path, RigidTransform(R, p))
        for _, _, name in self._forces:
            rgba = APPLIED_FORCE_RGBA if "applied" in name else ESTIMATED_FORCE_RGBA
            _set_arrow_objects(m, f"{MARKERS_PATH}/{name}", rgba, 0.008, 0.04)
            m.SetProperty(f"{MARKERS_PATH}/{name}", "visible", False)
        for i in range(self._slots):
            m.SetObject(f"{MARKERS_PATH}/detections/{i}", Sphere(0.025), DETECTION_RGBA)
            m.SetProperty(f"{MARKERS_PATH}/detections/{i}", "visible", False)

    def _publish(self, context):
        m, t = self._meshcat, context.get_time()
        for side in SIDES:
            port = self._desired[side]
            path = f"{MARKERS_PATH}/X_WE_desired_{side}"
            connected = port.HasValue(context)
            m.SetProperty(path, "visible", connected, t)
            if connected:
                m.SetTransform(path, port.Eval(context), t)
        for wrench, tcp, name in self._forces:
            path = f"{MARKERS_PATH}/{name}"
            f = wrench.Eval(context)[:3] if wrench.HasValue(context) else np.zeros(3)
            magnitude = float(np.linalg.norm(f))
            show = magnitude >= self._min_force and tcp.HasValue(context)
            m.SetProperty(path, "visible", show, t)
            if not show:
                continue
            length = self._force_scale * magnitude
            X_WT = tcp.Eval(context)
            m.SetTransform(
                path, RigidTransform(RotationMatrix.MakeFromOneVector(f, 2), X_WT.translation()), t
            )
            m.SetProperty(f"{path}/shaft", "scale", [1.0, 1.0, length], t)
            m.SetTransform(f"{path}/head", RigidTransform([0.0, 0.0, length]), t)
        detections = self._detections.Eval(context) if self._detections.HasValue(context) else []
        for i in range(self._slots):
            path = f"{MARKERS_PATH}/detections/{i}"
            p = detections[i].p_W_peduncle if i < len(detections) else None
            m.SetProperty(path, "visible", p is not None, t)
            if p is not None:
                m.SetTransform(path, RigidTransform(p), t)
