"""The leaves that hide an occluded bunch's peduncle, and what they hide of other bunches.

Leaves are axis-aligned boxes (W; centre and size in m) placed relative to the peduncle's top
P of the bunch they belong to (:mod:`canopies_drake.station.vineyard` builds them):

* ``hidden_from: all``: a leaf just on the robot's side (−y) of the peduncle and two flaps
  from it back past the peduncle, so that no viewpoint the arm reaches sees the stem;
* ``hidden_from: head``: one leaf 20 cm in front of the peduncle, from 10 cm below its top (the
  berries' top) to 5 mm below it, on the head camera's line of sight (moved along the row
  toward the head, from where the viewpoint of :class:`~canopies_drake.station_config.
  VineyardConfig` says the head is); a wrist camera looks over it or past its side.
  Straight in front of the peduncle instead, it let the head camera see every peduncle more
  than ~0.25 m along the row from the head, and hid the neighbour beyond it.

A leaf 22 cm wide also hides a neighbour's peduncle from the head camera's slanted line of
sight (:func:`shaded_peduncles`): within about 0.2 m on the far side from the robot for a leaf
7 cm in front (``all``), within ~0.16 m either way for the one on the line of sight
(``head``). A neighbour behind an ``all`` leaf is hidden from the wrist camera's nearby
viewpoints as well, so the row generator draws a row again when the leaves an occluded bunch
would have if hidden from all hide a neighbour
(:meth:`canopies_drake.station_config.VineyardConfig.layout`); one behind a ``head`` leaf is
hidden from the head only, as if by a leaf of its own, and a wrist viewpoint finds it.
"""

from __future__ import annotations

import numpy as np

from canopies_drake.bunch_geometry import PEDUNCLE_LENGTH, PEDUNCLE_RADIUS

#: The leaf in front of a peduncle hidden from all: its size (m) and its centre's offset from P.
OCCLUDING_LEAF_SIZE = (0.22, 0.01, 0.20)
OCCLUDING_LEAF_OFFSET = (0.0, -0.07, -0.06)
#: Beside it, two flaps from the leaf back past the peduncle: size, and the offset of the +x
#: one (the other is its mirror in x).
OCCLUDING_FLAP_SIZE = (0.01, 0.09, 0.11)
OCCLUDING_FLAP_OFFSET = (0.045, -0.025, -0.015)
#: The leaf of a peduncle hidden from the head only.
HEAD_LEAF_SIZE = (0.22, 0.01, 0.095)
HEAD_LEAF_OFFSET = (0.0, -0.20, -0.0525)

#: The head camera's optical centre (W, m) with the robot parked at the origin and the head
#: aimed at the row. It moves by up to ~2 cm with the aim along the row, which moves the shadow
#: of a leaf 7 cm in front of a peduncle ~1 m away by ~1.5 mm, well within the margin.
HEAD_VIEWPOINT = (-0.196, 0.075, 1.52)

#: How far [m] a line of sight to a neighbour's peduncle keeps from a leaf's box
#: (:func:`shaded_peduncles`): the detector needs most of the stem, and the head's aim and
#: pose vary by a few millimetres.
SIGHT_MARGIN = 0.01


def leaf_boxes(bunch, viewpoint) -> list[tuple[str, np.ndarray, tuple]]:
    """(name suffix, centre (W, m), size (m)) of each leaf of ``bunch`` (a
    :class:`~canopies_drake.station_config.BunchConfig`); none for an unoccluded bunch. The
    leaf of a bunch hidden from the head only is moved along the row onto the line of sight
    from ``viewpoint`` (W, m; the head camera) to the peduncle, so that it hides it from a
    slanted line of sight too (0.2 m in front, straight across it misses a peduncle more than
    ~0.25 m along the row from the head)."""
    top = np.asarray(bunch.peduncle_top, float)
    if not bunch.occluded:
        return []
    if bunch.hidden_from == "head":
        center = top + HEAD_LEAF_OFFSET
        depth = top[1] - viewpoint[1]  # the viewpoint's distance to the peduncle, across
        if depth > -HEAD_LEAF_OFFSET[1]:
            center[0] += HEAD_LEAF_OFFSET[1] * (top[0] - viewpoint[0]) / depth
        return [("", center, HEAD_LEAF_SIZE)]
    boxes = [("", top + OCCLUDING_LEAF_OFFSET, OCCLUDING_LEAF_SIZE)]
    for i, sign in enumerate((1.0, -1.0)):
        offset = np.multiply(OCCLUDING_FLAP_OFFSET, (sign, 1.0, 1.0))
        boxes.append((f"_flap_{i}", top + offset, OCCLUDING_FLAP_SIZE))
    return boxes


def _peduncle_points(bunch, samples: int = 7) -> np.ndarray:
    """Points (n × 3, W) on the stem's axis and its two sides along x, top to bottom."""
    top = np.asarray(bunch.peduncle_top, float)
    z = np.linspace(0.0, -PEDUNCLE_LENGTH, samples)
    return np.array(
        [top + (dx, 0.0, dz) for dz in z for dx in (-PEDUNCLE_RADIUS, 0.0, PEDUNCLE_RADIUS)]
    )


def _segments_hit_box(p0, points, center, half) -> bool:
    """Whether any segment from ``p0`` to a row of ``points`` passes through the box
    (``center``, half-sizes ``half``): the slab test (a segment parallel to a slab's faces
    is nudged by 1e-12 m off parallel)."""
    d = points - p0
    d = np.where(np.abs(d) < 1e-12, 1e-12, d)
    t0 = (center - half - p0) / d
    t1 = (center + half - p0) / d
    enter = np.maximum(np.minimum(t0, t1).max(axis=1), 0.0)
    leave = np.minimum(np.maximum(t0, t1).min(axis=1), 1.0)
    return bool(np.any(enter <= leave))


def shaded_peduncles(
    bunches, hiders, viewpoint, margin: float = SIGHT_MARGIN
) -> list[tuple[str, str]]:
    """(bunch, neighbour) for each bunch of ``bunches`` and each other bunch of ``hiders``
    whose leaves (each box grown by ``margin``) hide part of the bunch's peduncle seen from
    ``viewpoint`` (W, m): they cross a line of sight to a point along the stem's axis or
    sides."""
    p0 = np.asarray(viewpoint, float)
    boxes = [
        (hider.name, [(c, np.asarray(s) / 2 + margin) for _, c, s in leaf_boxes(hider, p0)])
        for hider in hiders
    ]
    shaded = []
    for bunch in bunches:
        points = _peduncle_points(bunch)
        for name, leaves in boxes:
            if name != bunch.name and any(
                _segments_hit_box(p0, points, center, half) for center, half in leaves
            ):
                shaded.append((bunch.name, name))
    return shaded
