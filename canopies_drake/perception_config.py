"""The cameras and the detector's typed configuration (:mod:`canopies_drake.systems.perception`)."""

import math
from dataclasses import dataclass, field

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


@dataclass
class CameraConfig:
    """One RGB-D camera: image size [px], horizontal field of view [deg] and ranges [m]."""

    width: int = 640
    height: int = 480
    fov_x_deg: float = 69.0  # Intel RealSense D435 colour camera
    clipping_near: float = 0.01
    clipping_far: float = 10.0
    depth_min: float = 0.07
    depth_max: float = 5.0

    def validate(self) -> None:
        for key in ("width", "height"):
            require_integer(key, getattr(self, key), 8, MAX_PIXELS, "px")
        require("fov_x_deg", self.fov_x_deg, 1.0 < self.fov_x_deg < 170.0, "1..170 deg")
        ranges = (self.clipping_near, self.depth_min, self.depth_max, self.clipping_far)
        if not (
            all(math.isfinite(v) for v in ranges)
            and 0 < self.clipping_near <= self.depth_min < self.depth_max <= self.clipping_far
            and self.clipping_far <= 1000.0
        ):
            raise ValueError(
                "clipping_near, depth_min, depth_max, clipping_far: expected finite "
                "0 < clipping_near <= depth_min < depth_max <= clipping_far <= 1000 in m, got "
                f"{', '.join(str(v) for v in ranges)}"
            )

    @property
    def fov_y(self) -> float:
        """Vertical field of view [rad] of square pixels with the horizontal ``fov_x_deg``."""
        return 2 * math.atan(math.tan(math.radians(self.fov_x_deg) / 2) * self.height / self.width)


def _wrist_camera() -> CameraConfig:
    # A quarter of the pixels: the wrist camera looks from 0.2–0.5 m, where 424x240 suffices.
    return CameraConfig(width=424, height=240)


@dataclass
class PerceptionConfig:
    """The detector stand-in (:mod:`canopies_drake.systems.perception`): cameras, decision
    threshold, timing and error model.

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

    head: CameraConfig = field(default_factory=CameraConfig)
    left_wrist: CameraConfig = field(default_factory=_wrist_camera)
    right_wrist: CameraConfig = field(default_factory=_wrist_camera)
    renderer_name: str = "vtk"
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
            try:
                getattr(self, name).validate()
            except ValueError as e:
                raise ValueError(f"{name}.{e}") from None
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
