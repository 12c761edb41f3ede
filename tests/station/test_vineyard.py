"""The vineyard: bunch masses and heights, and leaves that hide the occluded peduncles."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.scenarios import load_scenario
from canopies_drake.station.sim_station import make_parser
from canopies_drake.station.vineyard import (
    OCCLUDING_LEAF_SIZE,
    P_PG,
    add_vineyard,
    bunch_mass_properties,
)


@pytest.fixture(scope="module")
def scene():
    scenario = load_scenario("home_pose")
    plant = MultibodyPlant(0.002)
    make_parser(plant).AddModels(url="package://canopies_drake/canopies_robot/canopies_robot.sdf")
    bunches = add_vineyard(plant, scenario.vineyard)
    plant.Finalize()
    return scenario, plant, bunches, plant.CreateDefaultContext()


def test_bunches_hang_at_harvest_height_with_their_mass(scene):
    scenario, plant, bunches, context = scene
    assert len(bunches) == len(scenario.vineyard.bunches) == 3
    for handle in bunches:
        bodies = plant.GetBodyIndices(handle.model_instance)
        mass = sum(plant.get_body(b).default_mass() for b in bodies)
        assert mass == pytest.approx(handle.config.mass)
        assert 0.2 <= mass <= 0.5
        pedicel = plant.GetBodyByName("peduncle", handle.model_instance)
        assert pedicel.is_floating_base_body()
        p_WP = pedicel.EvalPoseInWorld(context).translation()
        assert p_WP == pytest.approx(handle.config.peduncle_top)
        com, inertia = bunch_mass_properties(handle.config)
        assert 1.2 <= p_WP[2] + com[2] <= 1.8  # the berries hang at 1.2–1.8 m
        assert inertia > 0


def _segment_hits_box(p0, p1, center, half):
    """Slab test: does the segment p0→p1 pass through the axis-aligned box?"""
    d = p1 - p0
    lo, hi = 0.0, 1.0
    for i in range(3):
        if abs(d[i]) < 1e-12:
            if abs(p0[i] - center[i]) > half[i]:
                return False
            continue
        t0, t1 = sorted(
            ((center[i] - half[i] - p0[i]) / d[i], (center[i] + half[i] - p0[i]) / d[i])
        )
        lo, hi = max(lo, t0), min(hi, t1)
    return lo <= hi


def test_a_leaf_hides_only_the_occluded_peduncle_from_the_robot(scene):
    scenario, plant, bunches, context = scene
    eye = plant.GetFrameByName("head_camera_optical").CalcPoseInWorld(context).translation()
    leaves = [plant.GetBodyByName(f"leaf_{b.config.name}") for b in bunches if b.config.occluded]
    assert len(leaves) == 1
    (leaf,) = leaves
    half = np.array(OCCLUDING_LEAF_SIZE) / 2
    center = leaf.EvalPoseInWorld(context).translation()
    for handle in bunches:
        p_WG = np.asarray(handle.config.peduncle_top) + P_PG
        hidden = _segment_hits_box(eye, p_WG, center, half)
        assert hidden == handle.config.occluded, handle.config.name
