"""A run's ``recording.html`` opens in headless Chromium and shows the robot and the safety
geometry.

The page is screenshotted twice: as written, and rewritten from the same Meshcat with the
robot's model instance hidden (which also hides the walls and collision spheres registered on
its bodies). The robot is visible if the first screenshot has many more pixels of the right
arm's blue than the control; the wall and the spheres likewise by their marker colours
(:mod:`canopies_drake.systems.markers`), which no other scene object has. The difference
against a control of the same scene keeps the test from passing on a page that draws anything
else in those hues.

Chromium is not installed at run time: without ``chromium`` the test skips, unless ``CI`` is
set (``.ci/run`` installs it), where it fails.
"""

import os
import shutil
import subprocess

import numpy as np
import pytest
from matplotlib.colors import rgb_to_hsv
from matplotlib.image import imread
from pydrake.geometry import Meshcat

from canopies_drake.runner import run
from canopies_drake.scenarios import load_scenario

ROBOT_PATH = "/drake/visualizer/canopies_robot"
# Headless flags measured to work here: --headless=new (plain --headless loops forever with a
# virtual time budget), software GL, no network or profile side effects.
FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,800",
    "--virtual-time-budget=3000",
    "--run-all-compositor-stages-before-draw",
]


def _chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        message = "chromium is not installed (.ci/run installs Debian's chromium)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return path


def _screenshot(chromium: str, html, png, profile) -> np.ndarray:
    """The page at ``html`` rendered to ``png``: an H x W x 3 float array in [0, 1]."""
    subprocess.run(
        [
            chromium,
            *FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={png}",
            f"file://{html.resolve()}",
        ],
        check=True,
        timeout=180,
        capture_output=True,
    )
    return imread(png)[..., :3]


def colour_counts(image: np.ndarray) -> dict[str, int]:
    """Pixels of the right arm's blue (diffuse 0.1 0.45 0.9, hue 208°), the wall's cyan (180°)
    and the spheres' yellow (51°), by hue band, among saturated, lit pixels (Meshcat's shading
    and the markers' transparency shift the value and saturation, not the hue band)."""
    hsv = rgb_to_hsv(np.clip(image, 0.0, 1.0))
    hue = hsv[..., 0] * 360
    coloured = (hsv[..., 1] > 0.3) & (hsv[..., 2] > 0.35)
    bands = {"right_arm_blue": (195, 225), "wall_cyan": (170, 190), "sphere_yellow": (45, 65)}
    return {k: int(np.sum(coloured & (hue >= lo) & (hue < hi))) for k, (lo, hi) in bands.items()}


@pytest.mark.slow
def test_recording_opens_in_headless_chromium_and_shows_the_robot(tmp_path):
    chromium = _chromium()
    meshcat = Meshcat()
    scenario = load_scenario("hand_guiding_validation", ["duration=1.5"])
    folder = run(scenario, tmp_path, name="browser", meshcat=meshcat)
    meshcat.SetProperty(ROBOT_PATH, "visible", False)
    control = tmp_path / "no_robot.html"
    control.write_text(meshcat.StaticHtml())

    shown = _screenshot(chromium, folder / "recording.html", tmp_path / "shown.png", tmp_path / "a")
    hidden = _screenshot(chromium, control, tmp_path / "hidden.png", tmp_path / "b")
    with_robot, without = colour_counts(shown), colour_counts(hidden)
    print("with robot", with_robot, "without", without)
    for colour, n in with_robot.items():
        # From Meshcat's default camera at 1280 x 800 the right arm covers ~2000 px, the wall
        # and the spheres ~15000 px each; the control keeps only the triads' blue axes (~150).
        assert n > 1000 and n > 5 * without[colour], (colour, with_robot, without)
