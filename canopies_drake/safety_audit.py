"""Every safety distance recomputed from Drake's own frame poses, independently of the controller.

The controller's CBF values come from its own kinematics (:mod:`canopies_drake.kinematics`,
screw Jacobians in numba) and task kernels (:mod:`canopies_drake.hqp.tasks`). A claim that the
CBFs hold should not rest on the same code that enforces them, so :class:`SafetyAudit` reads
the robot config's safety geometry and asks a MultibodyPlant of the robot for the pose of every
frame it names (``Frame.CalcPoseInWorld``), then measures each distance with plain numpy:
point to plane for the virtual walls, point to segment (a point is a segment whose ends
coincide) or point to box surface for the self-collision pairs. Margins are distance minus
threshold, in m; the joint-limit excess is how far past Table 1 a joint is, in rad or m.

For benchmarks and tests; ~0.1 ms per configuration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from canopies_drake.controller_config import ControllerConfig
from canopies_drake.joint_order import HEAD_JOINTS, MEASURED_JOINTS
from canopies_drake.robot_config import RobotConfig
from canopies_drake.robot_model import robot_model


@dataclass
class AuditResult:
    """One configuration's margins [m] (``names`` label them: ``wall:<wall>:<point>`` or
    ``pair:<obstacle>:<point>``) and its largest joint-limit excess [rad or m, 0 inside]."""

    names: list[str]
    margins: np.ndarray
    limit_excess: float

    @property
    def worst(self) -> float:
        return float(self.margins.min())


class SafetyAudit:
    """Recomputes the safety margins of ``robot``'s geometry with ``controller``'s thresholds
    at any measured configuration (19) and head (2)."""

    def __init__(self, robot: RobotConfig, controller: ControllerConfig):
        model = robot_model(robot)
        plant, self._instance = model.plant, model.instance
        self._plant, self._context = plant, plant.CreateDefaultContext()
        self._iq, _ = model.index_map(MEASURED_JOINTS)
        self._ih, _ = model.index_map(HEAD_JOINTS)
        self._q = plant.GetPositions(self._context, self._instance)
        safety = robot.safety
        frame_names = sorted(
            {p.frame for p in safety.points}
            | {w.frame for w in safety.walls}
            | {o.frame for o in safety.obstacles if o.kind == "box"}
        )
        self._frames = [plant.GetFrameByName(name, self._instance) for name in frame_names]
        self._frame_index = {name: k for k, name in enumerate(frame_names)}
        names = [p.name for p in safety.points]
        self._point_frames = np.array([self._frame_index[p.frame] for p in safety.points])
        self._point_offsets = np.array([p.offset for p in safety.points], float)
        # Each wall's unit normal and first point in its frame (Eq. 16, normal side positive).
        self._walls = []
        for w in safety.walls:
            p1, p2, p3 = (np.asarray(c, float) for c in w.plane)
            n = np.cross(p2 - p1, p3 - p1)
            idx = np.array([names.index(p) for p in w.points])
            self._walls.append((self._frame_index[w.frame], n / np.linalg.norm(n), p1, idx))
        self._wall_distance = controller.virtual_wall_min_distance
        obstacles = {o.name: o for o in safety.obstacles}
        thresholds = controller.self_collision_min_distance
        pairs = [
            (obstacles[p.obstacle], point, getattr(thresholds, p.threshold))
            for p in safety.pairs
            for point in p.points
        ]
        # Segment and point obstacles at once (a point is a segment whose ends coincide); box
        # obstacles one by one (the model has none today).
        segments = [(o, x, d) for o, x, d in pairs if o.kind != "box"]
        self._seg_point = np.array([names.index(x) for _, x, _ in segments], dtype=int)
        self._seg_a = np.array([names.index(o.points[0]) for o, _, _ in segments], dtype=int)
        self._seg_b = np.array([names.index(o.points[-1]) for o, _, _ in segments], dtype=int)
        self._seg_min = np.array([d for *_, d in segments])
        self._boxes = [(o, names.index(x), d) for o, x, d in pairs if o.kind == "box"]
        lo = np.array([j.position[0] for j in robot.joints])
        hi = np.array([j.position[1] for j in robot.joints])
        self._limits = (lo, hi)
        self.names = (
            [f"wall:{w.name}:{p}" for w in safety.walls for p in w.points]
            + [f"pair:{o.name}:{x}" for o, x, _ in segments]
            + [f"pair:{o.name}:{names[i]}" for o, i, _ in self._boxes]
        )

    def __call__(self, q: np.ndarray, head=(0.0, 0.0)) -> AuditResult:
        self._q[self._iq] = q
        self._q[self._ih] = head
        self._plant.SetPositions(self._context, self._instance, self._q)
        M = np.array([f.CalcPoseInWorld(self._context).GetAsMatrix34() for f in self._frames])
        R, t = M[:, :, :3], M[:, :, 3]
        k = self._point_frames
        P = np.einsum("kij,kj->ki", R[k], self._point_offsets) + t[k]
        margins = []
        for f, n_F, p1_F, idx in self._walls:
            n, p1 = R[f] @ n_F, R[f] @ p1_F + t[f]
            margins.append((P[idx] - p1) @ n - self._wall_distance)
        x, a, b = P[self._seg_point], P[self._seg_a], P[self._seg_b]
        ab = b - a
        length_sq = np.einsum("ij,ij->i", ab, ab)
        t = np.einsum("ij,ij->i", x - a, ab) / np.where(length_sq > 1e-12, length_sq, 1.0)
        t = np.where(length_sq > 1e-12, np.clip(t, 0.0, 1.0), 0.0)
        margins.append(np.linalg.norm(x - a - t[:, None] * ab, axis=1) - self._seg_min)
        margins.append(
            np.array([self._box_distance(o, P[i], R, t) - d for o, i, d in self._boxes], float)
        )
        lo, hi = self._limits
        joints = np.asarray(q, float)[3:]
        excess = float(np.max(np.maximum(joints - hi, lo - joints).clip(min=0.0)))
        return AuditResult(self.names, np.concatenate(margins), excess)

    def _box_distance(self, obstacle, x: np.ndarray, R, t) -> float:
        """Distance from ``x`` to the surface of a box obstacle, negative inside."""
        half = np.asarray(obstacle.size, float) / 2
        f = self._frame_index[obstacle.frame]
        local = R[f].T @ (x - t[f])
        if np.all(np.abs(local) <= half):  # inside: negative, by the depth to a face
            return -float(np.min(half - np.abs(local)))
        return float(np.linalg.norm(local - np.clip(local, -half, half)))
