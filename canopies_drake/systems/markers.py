"""What the Meshcat recording shows beyond the plant's own visuals: the safety tasks' geometry
(virtual walls, collision spheres) and the controller's signals (desired tool poses, detected
peduncles, forces on the tools).

Two mechanisms, chosen by what moves:

* Geometry fixed on a robot frame (walls, collision spheres) is registered on the plant as
  illustration-only geometry (:func:`canopies_drake.safety_geometry.register_safety_geometry`,
  before ``Finalize``), so the
  station's :class:`~pydrake.geometry.MeshcatVisualizer` draws and records it with the robot at
  no extra cost, and cameras (perception role) and contact (proximity role) never see it.
* Signals (:class:`RecordingMarkers`) are drawn under ``/drake/markers`` by a periodic publish
  at the recording rate; every ``Meshcat.SetTransform``/``SetProperty`` carries the context's
  time as ``time_in_recording``, so the same call updates a live browser and, while the
  visualizer records, writes the animation frame (the visualizer's own recording mechanism).

Colours (RGBA) are chosen apart from the robot's (grey base, orange left arm, blue right arm)
and the vineyard's (green leaves, purple berries, brown posts) so a screenshot can tell them
apart: walls cyan, collision spheres yellow (:mod:`canopies_drake.safety_geometry`),
:data:`DETECTION_RGBA` white,
:data:`APPLIED_FORCE_RGBA` red, :data:`ESTIMATED_FORCE_RGBA` magenta, desired-pose triads
x red, y green, z blue.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    Cylinder,
    Meshcat,
    MeshcatCone,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from canopies_drake.joint_order import SIDES
from canopies_drake.systems.perception import Detection

DETECTION_RGBA = Rgba(1.0, 1.0, 1.0, 1.0)
APPLIED_FORCE_RGBA = Rgba(0.9, 0.05, 0.05, 1.0)
ESTIMATED_FORCE_RGBA = Rgba(0.85, 0.1, 0.85, 1.0)
AXIS_RGBA = (Rgba(0.9, 0.1, 0.1, 1.0), Rgba(0.1, 0.8, 0.1, 1.0), Rgba(0.1, 0.2, 0.9, 1.0))

#: Meshcat path under which :class:`RecordingMarkers` draws.
MARKERS_PATH = "/drake/markers"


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
