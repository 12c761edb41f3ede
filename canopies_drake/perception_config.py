"""The cameras and the detector's typed configuration (:mod:`canopies_drake.systems.perception`).

The cameras are Drake's ``CameraConfig`` (a hardware_sim user's ``cameras:`` entries), of which
this package takes the image size, the intrinsics, the ranges and the renderer's name, and pins
the rest (:data:`PINNED`): poses, frame rate, image flags and LCM fields.
"""

import math
from dataclasses import dataclass, field

from pydrake.common.schema import Transform
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.sensors import CameraConfig

from canopies_drake.validation import (
    MAX_PIXELS,
    require,
    require_in,
    require_integer,
    require_seed,
    require_time,
)

#: The rendered cameras, each an optical frame of the robot model
#: (:data:`canopies_drake.systems.perception.CAMERA_FRAMES`).
CAMERAS = ("head", "left_wrist", "right_wrist")


#: The horizontal field of view [deg] of the robot's cameras: Intel RealSense D435 colour.
FOV_X_DEG = 69.0

#: The values of Drake's ``CameraConfig`` fields that the cameras here do not use, each pinned:
#: {field: (value, why)}. :func:`check_camera_config` refuses any other value.
PINNED = {
    "X_PB": (Transform(), "the camera sits at its optical frame of the robot model"),
    "X_BC": (Transform(), "the colour image is taken at the camera's body frame"),
    "X_BD": (Transform(), "the depth and label images are taken at the camera's body frame"),
    "renderer_class": ("", "every renderer is VTK with RenderEngineVtkParams()"),
    "background": (CameraConfig().background, "no colour image is read"),
    "fps": (
        CameraConfig().fps,
        "the cameras render on request, polled every perception_model.period",
    ),
    "capture_offset": (0.0, "the cameras render on request"),
    "output_delay": (0.0, "the detector's delay is perception_model.latency"),
    "rgb": (False, "the detector reads no colour image"),
    "depth": (True, "the detector reads the depth image"),
    "label": (True, "the detector reads the label image"),
    "show_rgb": (False, "no image window is shown"),
    "do_compress": (CameraConfig().do_compress, "no image goes out over LCM"),
    "lcm_bus": (CameraConfig().lcm_bus, "no image goes out over LCM"),
}


def make_camera_config(name: str, width: int, height: int) -> CameraConfig:
    """Drake's ``CameraConfig`` of the robot's camera ``name``: ``width`` x ``height`` px, the
    69° horizontal field of view with square pixels (``focal: !FovDegrees {x: 69}``; Drake
    derives the vertical one, 2 atan(tan(69°/2) height / width)), clipping 0.01-10 m, depth
    0.07-5 m, the ``vtk`` renderer, depth and label images. A width or height set over it keeps
    the 69° horizontal field of view, as the cameras' own config type did before this one.

    The intrinsics are those of the CameraInfo(width, height, fov_y) the cameras had before:
    the same for the 640x480 head camera, and 1 ulp apart (focal length 308.4619140785584
    against ...583 px) for the 424x240 wrist cameras; their images are the same."""
    return CameraConfig(
        width=width,
        height=height,
        focal=CameraConfig.FovDegrees(x=FOV_X_DEG),
        clipping_near=0.01,
        clipping_far=10.0,
        z_near=0.07,
        z_far=5.0,
        renderer_name="vtk",
        name=name,
        rgb=False,
        depth=True,
        label=True,
    )


def _same(a, b) -> bool:
    """Whether two values of a CameraConfig field are the same (Drake's structs compare by
    identity, so by their YAML)."""
    if isinstance(a, (bool, int, float, str)):
        return type(a) is type(b) and a == b
    return yaml_dump_typed(a) == yaml_dump_typed(b)


def check_camera_config(name: str, camera: CameraConfig) -> None:
    """Raises ValueError ``<name>.<field>: expected ..., got ...`` unless Drake's ``camera`` is
    one this package renders: ``name`` its key; ``width``, ``height`` 8..4096 px; ``focal``
    a ``FovDegrees`` (x, y in (1, 170) deg, one or both) or a ``FocalLength`` (x, y in
    (0, 10^5] px, one or both) whose fields of view lie in (1, 170) deg; ``center_x``,
    ``center_y`` unset (the image centre) or within the image [px]; finite 0 < clipping_near <=
    z_near < z_far <= clipping_far <= 1000 m (the depth image's range within the clipping
    range); any ``renderer_name``. Every other field is pinned (:data:`PINNED`, with the
    reasons): ``X_PB``, ``X_BC``, ``X_BD``, ``renderer_class``, ``background``, ``fps``,
    ``capture_offset``, ``output_delay``, ``rgb`` (false), ``depth`` and ``label`` (true),
    ``show_rgb``, ``do_compress``, ``lcm_bus``."""
    if camera.name != name:
        raise ValueError(f"{name}.name: expected {name!r} (the camera's key), got {camera.name!r}")
    for key in ("width", "height"):
        require_integer(f"{name}.{key}", getattr(camera, key), 8, MAX_PIXELS, "px")
    focal = camera.focal
    kind = type(focal).__name__
    given = [(k, getattr(focal, k)) for k in ("x", "y") if getattr(focal, k) is not None]
    if not given:
        raise ValueError(f"{name}.focal: expected !{kind} with x, y or both, got neither")
    for key, value in given:
        where = f"{name}.focal.{key}"
        if kind == "FovDegrees":
            require_in(where, value, 1.0, 170.0, "deg", open_low=True, open_high=True)
        else:
            require_in(where, value, 0.0, 1e5, "px", open_low=True)
    for key, size, f in (
        ("x", camera.width, camera.focal_x()),
        ("y", camera.height, camera.focal_y()),
    ):
        fov = math.degrees(2 * math.atan(size / 2 / f))
        require(
            f"{name}.focal",
            fov,
            1.0 < fov < 170.0,
            f"fields of view in (1, 170) deg ({key}: {fov:g} deg from !{kind} {dict(given)})",
        )
    for key, size in (("center_x", camera.width), ("center_y", camera.height)):
        value = getattr(camera, key)
        if value is not None:
            require_in(f"{name}.{key}", value, 0.0, size, "px (unset: the image centre)")
    ranges = (camera.clipping_near, camera.z_near, camera.z_far, camera.clipping_far)
    if not (
        all(math.isfinite(v) for v in ranges)
        and 0 < camera.clipping_near <= camera.z_near < camera.z_far <= camera.clipping_far
        and camera.clipping_far <= 1000.0
    ):
        raise ValueError(
            f"{name}.clipping_near, z_near, z_far, clipping_far: expected finite "
            "0 < clipping_near <= z_near < z_far <= clipping_far <= 1000 in m, got "
            f"{', '.join(str(v) for v in ranges)}"
        )
    for key, (value, why) in PINNED.items():
        actual = getattr(camera, key)
        if not _same(actual, value):
            raise ValueError(
                f"{name}.{key}: expected {_shown(value)} ({why}), got {_shown(actual)}"
            )


def _shown(value) -> str:
    if isinstance(value, (bool, int, float, str)):
        return repr(value)
    return " ".join(yaml_dump_typed(value).split())


@dataclass
class PerceptionConfig:
    """The detector stand-in (:mod:`canopies_drake.systems.perception`): cameras, decision
    threshold, timing and error model.

    ``head``, ``left_wrist``, ``right_wrist``: each camera as Drake's ``CameraConfig``
    (:func:`make_camera_config` gives the defaults, :func:`check_camera_config` the fields
    taken and those pinned), built with ``CameraConfig.MakeCameras`` into the perception's own
    render scene, one VTK renderer per ``renderer_name``. In a scenario file the field of view
    is a tagged value, ``focal: !FovDegrees {x: 60}`` (or ``!FocalLength {x: 500}`` in px).

    ``confidence_threshold``: a peduncle counts as found at this confidence or more (Fig. 14).
    ``visible_fraction_zero`` f_0 and ``visible_fraction_full`` f_1: the rendered detector's
    confidence is 0 for a peduncle of which a fraction f_0 or less is visible and rises
    linearly to 1 at f_1 and above
    (:func:`canopies_drake.systems.perception.confidence_of_fraction`).
    ``latency`` [s]: from taking a request to publishing its detections; ``period`` [s]: between
    checks for a new request. A bunch with fewer than ``min_bunch_pixels`` visible berry pixels
    is not detected. Noise acts on each reported 3-D point as an RGB-D sensor's error does: the
    point's image coordinates get Gaussian ``pixel_noise_std`` [px] and its depth
    ``depth_noise_std`` [m]; a visible bunch goes unreported with probability
    ``miss_probability``; every draw comes from ``seed`` and the request id. The scripted
    detector reports ``scripted_visible_confidence`` for a peduncle in view and
    ``scripted_occluded_confidence`` for one behind a leaf.
    """

    head: CameraConfig = field(default_factory=lambda: make_camera_config("head", 640, 480))
    # A quarter of the pixels: the wrist camera looks from 0.2–0.5 m, where 424x240 suffices.
    left_wrist: CameraConfig = field(
        default_factory=lambda: make_camera_config("left_wrist", 424, 240)
    )
    right_wrist: CameraConfig = field(
        default_factory=lambda: make_camera_config("right_wrist", 424, 240)
    )
    confidence_threshold: float = 0.9
    visible_fraction_zero: float = 0.3
    visible_fraction_full: float = 0.9
    latency: float = 0.2
    period: float = 0.05
    min_bunch_pixels: int = 30
    pixel_noise_std: float = 0.5
    depth_noise_std: float = 0.003
    miss_probability: float = 0.0
    seed: int = 0
    scripted_visible_confidence: float = 0.97
    scripted_occluded_confidence: float = 0.3

    def validate(self) -> None:
        for name in CAMERAS:
            check_camera_config(name, getattr(self, name))
        require(
            "confidence_threshold",
            self.confidence_threshold,
            0.0 < self.confidence_threshold <= 1.0,
            "a confidence in (0, 1]",
        )
        require(
            "visible_fraction_zero",
            self.visible_fraction_zero,
            0.0 <= self.visible_fraction_zero < 1.0,
            "a fraction 0 <= f_0 < 1",
        )
        require(
            "visible_fraction_full",
            self.visible_fraction_full,
            self.visible_fraction_zero < self.visible_fraction_full <= 1.0,
            f"a fraction f_0 = {self.visible_fraction_zero} < f_1 <= 1",
        )
        require_time("latency", self.latency)
        require_time("period", self.period, positive=True)
        # A bunch of more pixels than the smallest image has could never be detected.
        pixels = min(getattr(self, name).width * getattr(self, name).height for name in CAMERAS)
        require_integer("min_bunch_pixels", self.min_bunch_pixels, 1, pixels, "px (the images')")
        require_in("pixel_noise_std", self.pixel_noise_std, 0.0, 100.0, "px (a standard deviation)")
        require_in("depth_noise_std", self.depth_noise_std, 0.0, 1.0, "m (a standard deviation)")
        for key in (
            "miss_probability",
            "scripted_visible_confidence",
            "scripted_occluded_confidence",
        ):
            value = getattr(self, key)
            require(key, value, 0.0 <= value <= 1.0, "0..1")
        require_seed("seed", self.seed)

    def camera(self, name: str) -> CameraConfig:
        check_camera(name)
        return getattr(self, name)


def check_camera(name: str) -> None:
    """Raises ValueError unless ``name`` is one of :data:`CAMERAS`."""
    if name not in CAMERAS:
        raise ValueError(f"camera: expected one of {CAMERAS}, got {name!r}")
