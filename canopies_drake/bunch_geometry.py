"""A grape bunch's geometry, shared by the vineyard model, perception and the harvest FSM.

The peduncle frame P sits where the peduncle meets the cane (z up): the stem, a cylinder of
radius :data:`PEDUNCLE_RADIUS` and length :data:`PEDUNCLE_LENGTH`, hangs below it, and the
berries, an ellipsoid of semi-axes :data:`BERRY_RADII`, below the stem. :data:`P_PG` is the
grasp and cut point on the stem, in P. Units: m and kg.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # station_config draws rows with leaf_geometry, which uses this module
    from canopies_drake.station_config import BunchConfig

PEDUNCLE_LENGTH = 0.06  # m, from the cane to the top of the berries
PEDUNCLE_RADIUS = 0.006  # m, the stem cylinder
PEDUNCLE_MASS = 0.01  # kg, part of the bunch mass
#: The grasp/cut point on the peduncle, in the peduncle frame P (halfway down).
P_PG = np.array([0.0, 0.0, -PEDUNCLE_LENGTH / 2])
BERRY_RADII = (0.065, 0.065, 0.10)  # ellipsoid semi-axes, m
BERRY_COLLISION_RADIUS = 0.07


def bunch_mass_properties(bunch: BunchConfig) -> tuple[np.ndarray, float]:
    """The bunch's centre of mass in P (m) and its smallest central moment of inertia (kg·m²)."""
    a, _, c = BERRY_RADII
    z_berries, z_stem = -PEDUNCLE_LENGTH - c, -PEDUNCLE_LENGTH / 2
    m_berries = bunch.mass - PEDUNCLE_MASS
    z = (m_berries * z_berries + PEDUNCLE_MASS * z_stem) / bunch.mass
    # About a horizontal axis through the COM (the smaller of the two distinct moments).
    i_min = min(
        m_berries * 2 * a**2 / 5,
        m_berries * (a**2 + c**2) / 5
        + m_berries * (z_berries - z) ** 2
        + PEDUNCLE_MASS * (z_stem - z) ** 2,
    )
    return np.array([0.0, 0.0, z]), i_min
