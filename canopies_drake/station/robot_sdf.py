"""Generator of ``models/canopies_robot/canopies_robot.sdf``, the CANOPIES dual-arm robot.

The real robot has no public description; dimensions follow public PAL data (TIAGo Pro torso,
SEA arm, see ``shared/NOTES.md``) and Table 1 of the paper. The two arms are exact mirror
images through the robot's x–z plane, so Table 1's identical left/right limits mean mirrored
motions. Mirroring maps a point (x, y, z) to (x, −y, z) and a joint axis (a_x, a_y, a_z) to
(−a_x, a_y, −a_z) (a reflection flips the sense of rotation about axes in the mirror plane).

Frames (all in SI units):
  * ``base_link`` B: on the ground at the centre of the track footprint, x forward, z up.
  * ``torso_lift_link``: top of the lift column; shoulders and head hang off it.
  * Arm ``{side}_arm_{i}_link``: at zero angles the arm hangs straight down, every link frame
    aligned with the torso. Positive j1 swings the arm forward, positive j2 abducts it outward.
  * ``{side}_tool_link`` S: the tool side of the wrist F/T weld joint ``{side}_wrist_ft_joint``
    (the sensor frame); ``{side}_tcp`` T: between the finger tips, z along the approach
    direction, x along the finger opening.
  * Camera frames ``head_camera_optical`` and ``{side}_wrist_camera_optical`` follow Drake's
    RgbdSensor convention: z along the optical axis, x right, y down in the image.
  * Safety-task points ``{side}_cp_{k}`` (k = 1..5, shoulder side to tool tip) and obstacle
    frames ``torso_box_frame`` and ``head_sphere_frame``; their radii and box sizes live in
    ``configs/robot.yaml``.

Run ``python -m canopies_drake.station.robot_sdf`` to rewrite the model file; a test checks
that the committed file matches this generator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

MODEL_PATH = (
    Path(__file__).resolve().parents[2] / "models" / "canopies_robot" / "canopies_robot.sdf"
)

# Table 1 limits (rad, m and rad/s, m/s) in joint order 1..7, identical for both arms.
ARM_LOWER = (-0.73, -1.45, -2.41, -2.30, -2.42, -2.03, -3.48)
ARM_UPPER = (1.44, 1.47, 2.41, 1.49, 2.42, 2.03, 1.28)
ARM_VELOCITY = 1.95
ARM_EFFORT = (60.0, 60.0, 40.0, 40.0, 20.0, 20.0, 10.0)
ARM_MASS = (1.121, 1.044, 1.162, 1.044, 0.872, 0.708, 0.102)
# Joint i's origin in link i−1's frame (left arm; the right arm is mirrored), and its axis.
ARM_ORIGIN = (
    (0.0, 0.22, 0.35),  # j1 in torso_lift_link: the shoulder
    (0.0, 0.07, 0.0),
    (0.0, 0.0, -0.10),
    (0.0, 0.0, -0.22),  # j4 elbow: upper arm j2→j4 = 0.32 m
    (0.0, 0.0, -0.12),
    (0.0, 0.0, -0.20),  # j6 wrist pitch: forearm j4→j6 = 0.32 m
    (0.0, 0.0, -0.07),
)
ARM_AXIS = ((0, -1, 0), (1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1))
FLANGE_OFFSET = 0.08  # j7 → F/T flange; wrist (j6) to flange = 0.15 m
LINK_RADIUS = (0.055, 0.05, 0.05, 0.045, 0.045, 0.04, 0.04)

TOOL_MASS = 0.50  # palm and sensor housing; with fingers and blade the tool weighs 0.65 kg
FINGER_MASS = 0.05
CUTTER_MASS = 0.05
TCP_OFFSET = 0.15  # flange → tool centre point along the approach axis
FINGER_STROKE = 0.04  # each finger, fully open
CUTTER_STROKE = 0.8  # rad, fully closed

# The five safety points per arm: (link index, offset along the link's −z) and the TCP.
CONTROL_POINTS = ((2, 0.16), (4, 0.0), (5, 0.10), (7, 0.0), ("tcp", 0.0))


@dataclass(frozen=True)
class Inertia:
    mass: float
    ixx: float
    iyy: float
    izz: float
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def sdf(self) -> str:
        x, y, z = self.com
        return (
            f"<inertial><pose>{x:g} {y:g} {z:g} 0 0 0</pose><mass>{self.mass:g}</mass>"
            f"<inertia><ixx>{self.ixx:.6g}</ixx><iyy>{self.iyy:.6g}</iyy><izz>{self.izz:.6g}</izz>"
            "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
        )


def box_inertia(mass, sx, sy, sz, com=(0.0, 0.0, 0.0)) -> Inertia:
    return Inertia(
        mass,
        mass * (sy**2 + sz**2) / 12,
        mass * (sx**2 + sz**2) / 12,
        mass * (sx**2 + sy**2) / 12,
        com,
    )


def cylinder_z_inertia(mass, radius, length, com=(0.0, 0.0, 0.0)) -> Inertia:
    ixx = mass * (3 * radius**2 + length**2) / 12
    return Inertia(mass, ixx, ixx, mass * radius**2 / 2, com)


def _pose(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> str:
    return "<pose>" + " ".join(f"{v:.6g}" for v in (*xyz, *rpy)) + "</pose>"


def _box(name, size, xyz=(0, 0, 0), rgba="0.6 0.6 0.6 1", collide=True) -> str:
    geometry = (
        "<geometry><box><size>" + " ".join(f"{s:g}" for s in size) + "</size></box></geometry>"
    )
    out = (
        f'<visual name="{name}_visual">{_pose(xyz)}{geometry}'
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )
    if collide:
        out += f'<collision name="{name}_collision">{_pose(xyz)}{geometry}</collision>'
    return out


def _cylinder(
    name, radius, length, xyz=(0, 0, 0), rpy=(0, 0, 0), rgba="0.8 0.8 0.8 1", collide=True
):
    geometry = (
        f"<geometry><cylinder><radius>{radius:g}</radius><length>{length:g}</length>"
        "</cylinder></geometry>"
    )
    out = (
        f'<visual name="{name}_visual">{_pose(xyz, rpy)}{geometry}'
        f"<material><diffuse>{rgba}</diffuse></material></visual>"
    )
    if collide:
        out += f'<collision name="{name}_collision">{_pose(xyz, rpy)}{geometry}</collision>'
    return out


def _link(name, inertia: Inertia, body="", pose_relative_to=None, xyz=(0, 0, 0), rpy=(0, 0, 0)):
    pose = ""
    if pose_relative_to is not None:
        pose = (
            f'<pose relative_to="{pose_relative_to}">'
            + " ".join(f"{v:.6g}" for v in (*xyz, *rpy))
            + "</pose>"
        )
    return f'<link name="{name}">{pose}{inertia.sdf()}{body}</link>'


def _joint(
    name,
    kind,
    parent,
    child,
    axis=None,
    lower=None,
    upper=None,
    velocity=None,
    effort=0.0,
    damping=0.0,
    rotor_inertia=None,
    gear_ratio=None,
):
    out = f'<joint name="{name}" type="{kind}"><parent>{parent}</parent><child>{child}</child>'
    if axis is not None:
        out += "<axis><xyz>" + " ".join(f"{a:g}" for a in axis) + "</xyz><limit>"
        lo = -1e16 if lower is None else lower
        hi = 1e16 if upper is None else upper
        out += f"<lower>{lo:g}</lower><upper>{hi:g}</upper><effort>{effort:g}</effort>"
        if velocity is not None:
            out += f"<velocity>{velocity:g}</velocity>"
        out += f"</limit><dynamics><damping>{damping:g}</damping></dynamics></axis>"
    if rotor_inertia is not None:
        out += f"<drake:rotor_inertia>{rotor_inertia:g}</drake:rotor_inertia>"
        out += f"<drake:gear_ratio>{gear_ratio:g}</drake:gear_ratio>"
    return out + "</joint>"


def _frame(name, attached_to, xyz=(0, 0, 0), rpy=(0, 0, 0)):
    return f'<frame name="{name}" attached_to="{attached_to}">{_pose(xyz, rpy)}</frame>'


def _mirror(side, v, kind):
    """Maps a left-arm point or axis to ``side``."""
    if side == "left":
        return tuple(v)
    x, y, z = v
    return (x, -y, z) if kind == "point" else (-x, y, -z)


def _base() -> list[str]:
    chassis = _box("chassis", (1.1, 0.7, 0.30), (0, 0, 0.25), "0.25 0.25 0.28 1")
    tracks = "".join(
        _box(
            f"track_{s}", (1.1, 0.16, 0.22), (0, sign * 0.31, 0.11), "0.1 0.1 0.1 1", collide=False
        )
        for s, sign in (("l", 1), ("r", -1))
    )
    small = box_inertia(0.1, 0.1, 0.1, 0.1)
    parts = [
        _link("base_x_link", small),
        _link("base_y_link", small),
        _link("base_link", box_inertia(150.0, 1.1, 0.7, 0.4, (0, 0, 0.25)), chassis + tracks),
        _joint("base_x", "prismatic", "world", "base_x_link", (1, 0, 0), effort=5000, damping=0),
        _joint("base_y", "prismatic", "base_x_link", "base_y_link", (0, 1, 0), effort=5000),
        _joint("base_yaw", "revolute", "base_y_link", "base_link", (0, 0, 1), effort=2000),
    ]
    # Collecting box on the front of the base: a floor and four walls, 0.40 x 0.50 x 0.20 inside.
    wall, h = 0.01, 0.20
    walls = "".join(
        _box(n, s, p, "0.55 0.35 0.15 1")
        for n, s, p in (
            ("box_floor", (0.42, 0.52, wall), (0, 0, wall / 2)),
            ("box_front", (wall, 0.52, h), (0.205, 0, h / 2)),
            ("box_back", (wall, 0.52, h), (-0.205, 0, h / 2)),
            ("box_left", (0.42, wall, h), (0, 0.255, h / 2)),
            ("box_right", (0.42, wall, h), (0, -0.255, h / 2)),
        )
    )
    parts.append(
        _link(
            "collecting_box",
            box_inertia(1.5, 0.42, 0.52, 0.2, (0, 0, 0.08)),
            walls,
            "base_link",
            (0.30, 0, 0.40),
        )
    )
    parts.append(_joint("collecting_box_weld", "fixed", "base_link", "collecting_box"))
    return parts


def _torso_and_head() -> list[str]:
    column = _box("column", (0.23, 0.25, 0.37), (0, 0, 0.185), "0.85 0.85 0.85 1")
    upper = _box("torso", (0.25, 0.30, 0.45), (0, 0, 0.20), "0.9 0.9 0.9 1")
    # The sleeve that slides over the column, so the lift shows no gap (visual only).
    upper += _box("sleeve", (0.21, 0.23, 0.32), (0, 0, -0.14), "0.8 0.8 0.8 1", collide=False)
    head = _box("head", (0.15, 0.20, 0.12), (0.02, 0, 0.06), "0.3 0.3 0.35 1")
    return [
        _link(
            "torso_yaw_link",
            box_inertia(12.0, 0.23, 0.25, 0.37, (0, 0, 0.185)),
            column,
            "base_link",
            (-0.25, 0, 0.40),
        ),
        _joint(
            "torso_yaw",
            "revolute",
            "base_link",
            "torso_yaw_link",
            (0, 0, 1),
            -1.60,
            3.00,
            0.7,
            effort=200,
            damping=5.0,
            rotor_inertia=1e-4,
            gear_ratio=160,
        ),
        # The lift origin sits 0.77 m above the ground and travels 0.35 m (PAL TIAGo Pro); the
        # controller keeps to Table 1's 0.30 m (configs/robot.yaml).
        _link(
            "torso_lift_link",
            box_inertia(15.0, 0.25, 0.30, 0.45, (0, 0, 0.2)),
            upper,
            "base_link",
            (-0.25, 0, 0.77),
        ),
        _joint(
            "torso_lift",
            "prismatic",
            "torso_yaw_link",
            "torso_lift_link",
            (0, 0, 1),
            0.0,
            0.35,
            0.2,
            effort=1500,
            damping=50.0,
            rotor_inertia=1e-4,
            gear_ratio=1000,
        ),
        _link(
            "head_pan_link",
            cylinder_z_inertia(0.4, 0.04, 0.05),
            "",
            "torso_lift_link",
            (0, 0, 0.47),
        ),
        _joint(
            "head_pan",
            "revolute",
            "torso_lift_link",
            "head_pan_link",
            (0, 0, 1),
            -1.3,
            1.3,
            2.0,
            effort=10,
            damping=0.5,
            rotor_inertia=1e-5,
            gear_ratio=100,
        ),
        _link(
            "head_tilt_link",
            box_inertia(1.0, 0.15, 0.2, 0.12, (0.02, 0, 0.06)),
            head,
            "head_pan_link",
            (0, 0, 0.05),
        ),
        _joint(
            "head_tilt",
            "revolute",
            "head_pan_link",
            "head_tilt_link",
            (0, 1, 0),
            -1.0,
            0.8,
            2.0,
            effort=10,
            damping=0.5,
            rotor_inertia=1e-5,
            gear_ratio=100,
        ),
        # Optical frame: z forward along the head's x, x to the robot's right, y down.
        _frame(
            "head_camera_optical",
            "head_tilt_link",
            (0.10, 0, 0.07),
            (-math.pi / 2, 0, -math.pi / 2),
        ),
        _frame("torso_box_frame", "torso_lift_link", (0, 0, 0.20)),
        _frame("head_sphere_frame", "head_tilt_link", (0.02, 0, 0.06)),
    ]


def _arm(side: str) -> list[str]:
    parts = []
    parent = "torso_lift_link"
    colour = "0.95 0.55 0.1 1" if side == "left" else "0.1 0.45 0.9 1"
    for i in range(7):
        link = f"{side}_arm_{i + 1}_link"
        # Each link reaches down to the next joint origin (or the flange, for link 7).
        length = -ARM_ORIGIN[i + 1][2] if i < 6 else FLANGE_OFFSET
        radius = LINK_RADIUS[i]
        body = ""
        if length > 0:
            body = _cylinder(
                f"{side}_arm_{i + 1}", radius, length, (0, 0, -length / 2), rgba=colour
            )
        inertia = cylinder_z_inertia(ARM_MASS[i], radius, max(length, 0.06), (0, 0, -length / 2))
        parts.append(_link(link, inertia, body, parent, _mirror(side, ARM_ORIGIN[i], "point")))
        parts.append(
            _joint(
                f"{side}_arm_{i + 1}",
                "revolute",
                parent,
                link,
                _mirror(side, ARM_AXIS[i], "axis"),
                ARM_LOWER[i],
                ARM_UPPER[i],
                ARM_VELOCITY,
                effort=ARM_EFFORT[i],
                damping=0.5,
                rotor_inertia=1e-4,
                gear_ratio=100,
            )
        )
        parent = link
    parts.append(
        _frame(
            f"{side}_wrist_camera_optical",
            f"{side}_arm_7_link",
            _mirror(side, (0.075, 0.0, -0.02), "point"),
            (math.pi, 0, -math.pi / 2),
        )
    )
    parts += _tool(side, parent)
    for k, (where, offset) in enumerate(CONTROL_POINTS, start=1):
        attached = f"{side}_tcp" if where == "tcp" else f"{side}_arm_{where}_link"
        parts.append(_frame(f"{side}_cp_{k}", attached, (0, 0, -offset)))
    return parts


def _tool(side: str, link7: str) -> list[str]:
    tool = f"{side}_tool_link"
    palm = _box(f"{side}_palm", (0.10, 0.08, 0.07), (0, 0, -0.055), "0.2 0.2 0.2 1")
    housing = _cylinder(
        f"{side}_ft_housing", 0.045, 0.02, (0, 0, -0.01), rgba="0.7 0.7 0.7 1", collide=False
    )
    finger_len = TCP_OFFSET - 0.09
    parts = [
        _link(
            tool,
            box_inertia(TOOL_MASS, 0.1, 0.08, 0.09, (0, 0, -0.05)),
            housing + palm,
            link7,
            (0, 0, -FLANGE_OFFSET),
        ),
        # The F/T sensor: the reaction wrench of this weld is what the wrist sensor measures.
        _joint(f"{side}_wrist_ft_joint", "fixed", link7, tool),
        # TCP: approach direction z = −z of the link frames, x along the finger opening.
        _frame(f"{side}_tcp", tool, (0, 0, -TCP_OFFSET), (math.pi, 0, 0)),
    ]
    for name, sign in (("a", 1), ("b", -1)):
        finger = f"{side}_gripper_finger_{name}_link"
        body = _box(
            f"{side}_finger_{name}",
            (0.012, 0.03, finger_len),
            (sign * 0.006, 0, -finger_len / 2),
            "0.3 0.3 0.3 1",
        )
        parts.append(
            _link(
                finger,
                box_inertia(FINGER_MASS, 0.012, 0.03, finger_len, (0, 0, -finger_len / 2)),
                body,
                tool,
                (sign * 0.0, 0, -0.09),
            )
        )
        parts.append(
            _joint(
                f"{side}_gripper_finger_{name}",
                "prismatic",
                tool,
                finger,
                (sign, 0, 0),
                0.0,
                FINGER_STROKE,
                0.1,
                effort=40,
                damping=2.0,
                rotor_inertia=1e-6,
                gear_ratio=100,
            )
        )
    blade = f"{side}_cutter_link"
    parts.append(
        _link(
            blade,
            box_inertia(CUTTER_MASS, 0.05, 0.004, 0.02, (0.025, 0, 0)),
            _box(
                f"{side}_blade",
                (0.05, 0.004, 0.02),
                (0.025, 0, 0),
                "0.75 0.75 0.8 1",
                collide=False,
            ),
            tool,
            (-0.04, 0.03, -0.11),
        )
    )
    parts.append(
        _joint(
            f"{side}_cutter",
            "revolute",
            tool,
            blade,
            (0, -1, 0),
            0.0,
            CUTTER_STROKE,
            4.0,
            effort=10,
            damping=0.05,
            rotor_inertia=1e-6,
            gear_ratio=100,
        )
    )
    return parts


def robot_sdf() -> str:
    """Returns the robot's SDFormat text."""
    parts = _base() + _torso_and_head() + _arm("left") + _arm("right")
    members = "".join(f"<drake:member>{name}</drake:member>" for name in _link_names(parts))
    # The controller keeps the robot away from itself; physics between its own parts would only
    # fight that controller at the margins, so self-contact is filtered.
    group = (
        f'<drake:collision_filter_group name="robot_self">{members}'
        "<drake:ignored_collision_filter_group>robot_self</drake:ignored_collision_filter_group>"
        "</drake:collision_filter_group>"
    )
    body = "\n  ".join(parts)
    return (
        '<?xml version="1.0"?>\n'
        "<!-- Generated by canopies_drake/station/robot_sdf.py; edit that file, not this one. -->\n"
        '<sdf version="1.9" xmlns:drake="http://drake.mit.edu">\n'
        '<model name="canopies_robot">\n  '
        f"{body}\n  {group}\n</model>\n</sdf>\n"
    )


def _link_names(parts: list[str]) -> list[str]:
    return [p.split('"')[1] for p in parts if p.startswith("<link ")]


def main() -> None:
    MODEL_PATH.write_text(robot_sdf())
    print(f"wrote {MODEL_PATH}")


if __name__ == "__main__":
    main()
