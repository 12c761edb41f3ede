"""The safety tasks' geometry as shapes on robot frames, and its registration on a plant.

:func:`safety_shapes` sizes the virtual walls and collision spheres so that a drawn overlap
means a CBF at its limit; :func:`register_safety_geometry` puts them on a plant as
illustration-only geometry (before ``Finalize``), so a MeshcatVisualizer draws and records them
with the robot, and cameras (perception role) and contact (proximity role) never see them.
Colours: :data:`WALL_RGBA` cyan, :data:`SPHERE_RGBA` yellow (apart from the robot's and the
vineyard's; :mod:`canopies_drake.systems.markers` has the signal markers' colours).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    Box,
    Capsule,
    GeometryInstance,
    IllustrationProperties,
    Rgba,
    Shape,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.controller_config import ControllerConfig
from canopies_drake.robot_config import RobotConfig

WALL_RGBA = Rgba(0.0, 0.8, 0.8, 0.35)
SPHERE_RGBA = Rgba(1.0, 0.85, 0.0, 0.3)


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
