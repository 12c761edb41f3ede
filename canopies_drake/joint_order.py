"""The one definition of the robot's joint-vector orders, used by every layer.

Commanded velocities (18, what the controller outputs, Section 3.1 of the paper):
    base v [m/s], base ω [rad/s]; torso yaw [rad/s], torso lift [m/s];
    left arm 1..7 [rad/s]; right arm 1..7 [rad/s].
Measured positions (19, what the station reports):
    base x [m], base y [m], base yaw [rad] (planar pose of the base frame B in W);
    torso yaw [rad], torso lift [m]; left arm 1..7 [rad]; right arm 1..7 [rad].
Measured velocities use the position layout (ẋ, ẏ, yaw rate, ...), 19 entries.
The base is a unicycle: (ẋ, ẏ, yaw rate) = (v cos yaw, v sin yaw, ω).

Wrench vectors on ports are ordered [f_x, f_y, f_z, τ_x, τ_y, τ_z] (N, N·m), as in the paper's
Eq. (22) and Drake's ``lcmt_force_torque`` — not Drake's SpatialForce order [τ; f].
"""

from __future__ import annotations

ARM_JOINTS_PER_SIDE = 7
SIDES = ("left", "right")

BASE_POSITION_JOINTS = ("base_x", "base_y", "base_yaw")
BASE_VELOCITY_NAMES = ("base_v", "base_omega")
TORSO_JOINTS = ("torso_yaw", "torso_lift")
ARM_JOINTS = {
    side: tuple(f"{side}_arm_{i}" for i in range(1, ARM_JOINTS_PER_SIDE + 1)) for side in SIDES
}
HEAD_JOINTS = ("head_pan", "head_tilt")
TOOL_JOINTS = {
    side: (f"{side}_gripper_finger_a", f"{side}_gripper_finger_b", f"{side}_cutter")
    for side in SIDES
}

#: Joints whose positions are measured and (except the base) velocity-commanded, in order.
MEASURED_JOINTS = BASE_POSITION_JOINTS + TORSO_JOINTS + ARM_JOINTS["left"] + ARM_JOINTS["right"]
#: Names of the 18 entries of the joint velocity command, in order.
COMMANDED_VELOCITIES = BASE_VELOCITY_NAMES + TORSO_JOINTS + ARM_JOINTS["left"] + ARM_JOINTS["right"]

NUM_MEASURED = len(MEASURED_JOINTS)  # 19
NUM_COMMANDED = len(COMMANDED_VELOCITIES)  # 18


def arm_slice(side: str, layout: str = "commanded") -> slice:
    """Slice of ``side``'s seven arm joints in the commanded (18) or measured (19) layout."""
    if side not in SIDES:
        raise ValueError(f"side must be one of {SIDES}, got {side!r}")
    offset = {"commanded": 4, "measured": 5}[layout]
    start = offset + (0 if side == "left" else ARM_JOINTS_PER_SIDE)
    return slice(start, start + ARM_JOINTS_PER_SIDE)
