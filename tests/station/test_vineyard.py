"""The vineyard: bunch masses and heights, and leaves that hide the occluded peduncles."""

import dataclasses
import re

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from canopies_drake.bunch_geometry import P_PG, bunch_mass_properties
from canopies_drake.campaign.spec import load_campaign, run_overrides, run_parameters
from canopies_drake.config import ConfigError
from canopies_drake.leaf_geometry import OCCLUDING_LEAF_SIZE, leaf_boxes, shaded_peduncles
from canopies_drake.robot_model import make_parser
from canopies_drake.scenarios import load_scenario
from canopies_drake.station.vineyard import add_vineyard
from canopies_drake.station_config import BunchConfig, VineyardConfig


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


RANDOM_ROW = [
    "vineyard.random_bunches.count=3",
    "vineyard.random_bunches.seed=7",
    "vineyard.random_bunches.occluded_probability=0.5",
    "vineyard.random_bunches.x_range=[-0.8, 1.4]",
]


def test_a_seeded_random_row_is_reproducible_spaced_and_in_range():
    base = load_scenario("home_pose")
    row = load_scenario("home_pose", RANDOM_ROW).vineyard
    again = load_scenario("home_pose", RANDOM_ROW).vineyard
    other = load_scenario("home_pose", RANDOM_ROW + ["vineyard.random_bunches.seed=8"]).vineyard
    bunches = row.layout()
    assert bunches == again.layout() and bunches != other.layout()
    assert bunches[:3] == base.vineyard.bunches  # the listed bunches come first, unchanged
    spec = row.random_bunches
    added = bunches[3:]
    assert [b.name for b in added] == ["random_0", "random_1", "random_2"]
    xs = [b.peduncle_top[0] for b in bunches]
    assert min(abs(a - b) for i, a in enumerate(xs) for b in xs[i + 1 :]) >= spec.min_spacing
    for b in added:
        x, y, z = b.peduncle_top
        assert spec.x_range[0] <= x <= spec.x_range[1] and y == row.cane_y
        assert spec.depth_range[0] <= row.cane_height - z <= spec.depth_range[1]
        assert spec.mass_range[0] <= b.mass <= spec.mass_range[1]
    plant = MultibodyPlant(0.002)
    handles = add_vineyard(plant, row)
    assert [h.config.name for h in handles] == [b.name for b in bunches]
    assert plant.HasModelInstanceNamed("vineyard")


KEY = "vineyard.random_bunches.head_only_probability"


def test_head_only_occlusion_changes_nothing_else_in_the_row():
    rows = [
        load_scenario(
            "home_pose",
            [*RANDOM_ROW, "vineyard.random_bunches.count=5", f"{KEY}={p}"],
        ).vineyard.layout()[3:]
        for p in (0.0, 0.5, 1.0)
    ]
    strip = [[dataclasses.replace(b, hidden_from="all") for b in row] for row in rows]
    assert strip[0] == strip[1] == strip[2]  # same places, masses and occlusions
    assert any(b.occluded for b in rows[0])
    assert all(b.hidden_from == "all" for b in rows[0])
    assert all(b.hidden_from == "head" for b in rows[2])
    assert {b.hidden_from for b in rows[1]} <= {"all", "head"}


@pytest.mark.parametrize(
    "override, message",
    [
        ("vineyard.random_bunches.count=9", "vineyard.random_bunches: cannot place 9 bunches"),
        ("vineyard.random_bunches.x_range=[0.5, 0.1]", "vineyard.random_bunches.x_range"),
        ("vineyard.random_bunches.mass_range=[0.01, 0.3]", "vineyard.random_bunches.mass_range"),
        ("vineyard.random_bunches.count=-1", "vineyard.random_bunches.count"),
        (f"{KEY}=1.5", f"{KEY}: expected 0..1, got 1.5"),
        ("vineyard.random_bunches.cuont=2", "vineyard.random_bunches.cuont: unknown key"),
    ],
)
def test_a_bad_random_row_is_one_clear_error(override, message):
    with pytest.raises(ConfigError, match=re.escape(message)) as error:
        load_scenario("home_pose", [override])
    assert "home_pose.yaml" in str(error.value)


def _field_row(run: int) -> VineyardConfig:
    spec = load_campaign("field")
    overrides = run_overrides(spec, load_scenario(spec.scenario), run_parameters(spec, run))
    return load_scenario(spec.scenario, overrides).vineyard


def _shaded(row: VineyardConfig) -> list:
    bunches = row.layout()
    hiders = [dataclasses.replace(b, hidden_from="all") for b in bunches if b.occluded]
    return shaded_peduncles(bunches, hiders, row.viewpoint)


@pytest.mark.parametrize("run", [91, 139, 181])
def test_no_leaf_of_a_field_row_hides_a_neighbours_peduncle(run):
    """Runs 91, 139 and 181 of the field campaign drew a bunch 0.18-0.19 m beside one hidden
    from all, whose leaf also hid the neighbour from the head and the wrist camera: the robot
    asked for help for a bunch its label said a camera could see. Those rows are drawn again."""
    row = _field_row(run)
    assert _shaded(row) == []
    xs = [b.peduncle_top[0] for b in row.layout()]
    assert min(np.diff(xs)) >= row.random_bunches.min_spacing


def test_a_row_that_cannot_keep_its_leaves_off_its_neighbours_is_refused():
    ok = load_scenario(
        "random_row_harvest",
        [
            "vineyard.random_bunches.occluded_probability=1.0",
            "vineyard.random_bunches.x_range=[0, 0.45]",
        ],
    ).vineyard
    assert all(b.occluded for b in ok.layout()) and _shaded(ok) == []
    with pytest.raises(ConfigError, match=r"random_bunches: cannot place 3 bunches .* viewpoint"):
        load_scenario(
            "random_row_harvest",
            [
                "vineyard.random_bunches.occluded_probability=1.0",
                "vineyard.random_bunches.x_range=[0.3, 0.7]",
            ],
        )
    with pytest.raises(ConfigError, match=r"viewpoint\[1\]: expected a number in .* m, got nan"):
        load_scenario("random_row_harvest", ["vineyard.viewpoint=[0, .nan, 1]"])


def test_a_head_only_leaf_hangs_on_the_line_of_sight_from_the_viewpoint():
    viewpoint = np.array([-0.2, 0.1, 1.5])
    for x in (-0.4, 0.0, 0.6):
        top = np.array([x, 0.8, 1.62])
        head = BunchConfig("a", list(top), occluded=True, hidden_from="head")
        ((_, center, size),) = leaf_boxes(head, viewpoint)
        t = (center[1] - viewpoint[1]) / (top[1] - viewpoint[1])
        assert center[1] == pytest.approx(top[1] - 0.20)
        assert center[0] == pytest.approx(viewpoint[0] + t * (top[0] - viewpoint[0]))
        assert center[2] == pytest.approx(top[2] - 0.0525) and size == (0.22, 0.01, 0.095)
        hidden = dataclasses.replace(head, hidden_from="all")
        boxes = leaf_boxes(hidden, viewpoint)
        assert [s for s, _, _ in boxes] == ["", "_flap_0", "_flap_1"]
        np.testing.assert_allclose(boxes[0][1], top + (0.0, -0.07, -0.06))  # not moved
    assert leaf_boxes(BunchConfig("b", [0.0, 0.8, 1.6]), viewpoint) == []
