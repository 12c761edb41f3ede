"""The vineyard scene: a pergola row with posts, a fruiting cane, leaves and grape bunches.

Each bunch is its own model instance, a free body ``peduncle`` whose frame P sits where the
peduncle meets the cane (z up), with the berries welded below it. Bunches are held on the vine
and in the gripper by spring–damper attachments (:mod:`canopies_drake.station.attachments`), not
by joints, so cutting and grasping only switch forces on and off.

Leaves are visual-only thin boxes (leaves are soft; a rigid leaf would stop the arm), each its
own body so perception's label images tell them apart; an occluded bunch gets the leaves of
:func:`canopies_drake.leaf_geometry.leaf_boxes` on the robot's side (−y) of its peduncle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.bunch_geometry import (
    BERRY_COLLISION_RADIUS,
    BERRY_RADII,
    PEDUNCLE_LENGTH,
    PEDUNCLE_MASS,
    PEDUNCLE_RADIUS,
)
from canopies_drake.leaf_geometry import leaf_boxes
from canopies_drake.station_config import BunchConfig, VineyardConfig

_GREEN = "0.2 0.55 0.15 1"
_WOOD = "0.45 0.3 0.15 1"


@dataclass
class BunchHandle:
    """A bunch in the plant: its config and its peduncle body's model instance and name."""

    config: BunchConfig
    model_instance: object
    body_name: str = "peduncle"


def _inertial(mass, radii, z):
    a, b, c = radii
    ixx, iyy, izz = mass * (b**2 + c**2) / 5, mass * (a**2 + c**2) / 5, mass * (a**2 + b**2) / 5
    return (
        f"<inertial><pose>0 0 {z:g} 0 0 0</pose><mass>{mass:g}</mass><inertia>"
        f"<ixx>{ixx:.6g}</ixx><iyy>{iyy:.6g}</iyy><izz>{izz:.6g}</izz>"
        "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )


def bunch_sdf(bunch: BunchConfig) -> str:
    """SDFormat of one bunch: body ``peduncle`` (free) with berries welded below."""
    a, b, c = BERRY_RADII
    zb = -PEDUNCLE_LENGTH - c
    return f"""<?xml version="1.0"?>
<sdf version="1.9">
<model name="{bunch.name}">
  <link name="peduncle">
    {_inertial(PEDUNCLE_MASS, (0.005, 0.005, PEDUNCLE_LENGTH / 2), -PEDUNCLE_LENGTH / 2)}
    <visual name="stem"><pose>0 0 {-PEDUNCLE_LENGTH / 2:g} 0 0 0</pose>
      <geometry><cylinder><radius>{PEDUNCLE_RADIUS:g}</radius><length>{PEDUNCLE_LENGTH:g}</length></cylinder>
      </geometry><material><diffuse>0.35 0.5 0.1 1</diffuse></material></visual>
  </link>
  <link name="berries">
    {_inertial(bunch.mass - PEDUNCLE_MASS, BERRY_RADII, zb)}
    <visual name="berries"><pose>0 0 {zb:g} 0 0 0</pose>
      <geometry><ellipsoid><radii>{a:g} {b:g} {c:g}</radii></ellipsoid></geometry>
      <material><diffuse>0.45 0.1 0.45 1</diffuse></material></visual>
    <collision name="berries"><pose>0 0 {zb + 0.02:g} 0 0 0</pose>
      <geometry><sphere><radius>{BERRY_COLLISION_RADIUS:g}</radius></sphere></geometry></collision>
  </link>
  <joint name="berries_weld" type="fixed"><parent>peduncle</parent><child>berries</child></joint>
</model>
</sdf>
"""


def _box_link(name, size, xyz, rgba, collide):
    geometry = (
        "<geometry><box><size>" + " ".join(f"{s:g}" for s in size) + "</size></box></geometry>"
    )
    pose = "<pose>" + " ".join(f"{v:g}" for v in xyz) + " 0 0 0</pose>"
    collision = f'<collision name="c">{geometry}</collision>' if collide else ""
    return (
        f'<link name="{name}">{pose}<visual name="v">{geometry}'
        f"<material><diffuse>{rgba}</diffuse></material></visual>{collision}</link>"
    )


def trellis_sdf(config: VineyardConfig) -> str:
    """SDFormat of the static row (welded to the world by the caller): posts, cane, leaves."""
    links = []
    for i, x in enumerate(config.post_xs):
        links.append(
            _box_link(
                f"post_{i}",
                (0.08, 0.08, config.post_height),
                (x, config.post_y, config.post_height / 2),
                _WOOD,
                True,
            )
        )
    x0, x1 = min(config.post_xs), max(config.post_xs)
    links.append(
        _box_link(
            "cane",
            (x1 - x0, 0.02, 0.02),
            ((x0 + x1) / 2, config.cane_y, config.cane_height),
            _WOOD,
            True,
        )
    )
    # The wire from the post tops to the cane, and a leaf canopy above the cane.
    links.append(
        _box_link(
            "wire",
            (x1 - x0, abs(config.post_y - config.cane_y), 0.01),
            ((x0 + x1) / 2, (config.post_y + config.cane_y) / 2, config.post_height - 0.05),
            "0.5 0.5 0.5 1",
            False,
        )
    )
    rng = np.random.default_rng(config.random_bunches.seed)
    for i, x in enumerate(np.arange(x0 + 0.15, x1, 0.3)):
        y = config.cane_y + rng.uniform(-0.15, 0.15)
        links.append(
            _box_link(
                f"canopy_leaf_{i}",
                (0.25, 0.25, 0.01),
                (x, y, config.cane_height + 0.12),
                _GREEN,
                False,
            )
        )
    for b in config.layout():
        # The shoot the peduncle grows from, down from the cane (visual only).
        x, y, z = b.peduncle_top
        length = config.cane_height - z
        if length > 1e-3:
            links.append(
                _box_link(
                    f"shoot_{b.name}",
                    (0.008, 0.008, length),
                    (x, y, z + length / 2),
                    "0.35 0.5 0.1 1",
                    False,
                )
            )
        for suffix, center, size in leaf_boxes(b, config.viewpoint):
            links.append(_box_link(f"leaf_{b.name}{suffix}", size, center, _GREEN, False))
    joints = "".join(
        f'<joint name="{link.split(chr(34))[1]}_weld" type="fixed"><parent>world</parent>'
        f"<child>{link.split(chr(34))[1]}</child></joint>"
        for link in links
    )
    return (
        '<?xml version="1.0"?>\n<sdf version="1.9"><model name="vineyard">'
        + "".join(links)
        + joints
        + "</model></sdf>\n"
    )


def add_vineyard(plant: MultibodyPlant, config: VineyardConfig) -> list[BunchHandle]:
    """Adds the row and its bunches to ``plant`` (before Finalize); bunches start hanging."""
    parser = Parser(plant)
    parser.AddModelsFromString(trellis_sdf(config), "sdf")
    handles = []
    for bunch in config.layout():
        (instance,) = parser.AddModelsFromString(bunch_sdf(bunch), "sdf")
        body = plant.GetBodyByName("peduncle", instance)
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(np.asarray(bunch.peduncle_top)))
        handles.append(BunchHandle(bunch, instance))
    return handles
