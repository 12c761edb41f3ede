"""The checks that the configs' ``validate()`` methods share, and the bounds they check against.

Each check raises ``ValueError("<key>: expected <form>, got <value>")``; the loader
(:func:`canopies_drake.config.load_typed`) prefixes the file or the ``--set`` argument and the
key's path. NaN and ±inf fail every check (the loader also refuses them in the YAML, before any
``validate()`` runs, except in the fields a dataclass lists in ``INFINITE_OK``).

The bounds are not physics: they keep a typo or a unit slip (a time in ms, a force in mN) from
becoming a run that hangs, renders gigapixel images or steps a plant a billion times. Each sits
one to three orders of magnitude beyond the values in ``configs/``.

This module is the config layer's: it imports nothing of Drake or of the layers above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

#: The longest run [s], and so the longest time, delay or timeout any config may name.
MAX_TIME = 3600.0
#: The largest distance from W's origin [m]: the row and the robot stay within it.
MAX_DISTANCE = 100.0
#: The largest force [N] and torque [N·m] a push, a bias or a threshold may name: an F/T
#: sensor's range on a 20 kg arm.
MAX_FORCE = 1000.0
MAX_TORQUE = 100.0
#: Seeds are 32-bit: every generator here takes them, and campaigns draw them below 10^6.
MAX_SEED = 2**32 - 1
#: The most bunches a row may hold, listed and random together (each is a free body).
MAX_BUNCHES = 100
#: The largest camera image side [px].
MAX_PIXELS = 4096


def require(key: str, value: float, ok: bool, expected: str) -> None:
    """Raises ValueError ``key: expected <expected>, got <value>`` unless ``value`` is finite
    and ``ok`` (the range check, which NaN fails anyway)."""
    if not (_finite(value) and ok):
        raise ValueError(f"{key}: expected {expected}, got {value}")


def _finite(value) -> bool:
    try:
        return math.isfinite(value)
    except (TypeError, OverflowError):
        return False


def _interval(low: float, high: float, unit: str, open_low: bool, open_high: bool) -> str:
    text = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
    return f"{text} {unit}".rstrip()


def require_in(
    key: str,
    value: float,
    low: float,
    high: float,
    unit: str = "",
    *,
    open_low: bool = False,
    open_high: bool = False,
) -> None:
    """Raises ValueError unless ``value`` is a finite number in [low, high] (``open_low``:
    above ``low``; ``open_high``: below ``high``), ``unit`` its unit for the message."""
    ok = _finite(value) and (low < value if open_low else low <= value)
    ok = ok and (value < high if open_high else value <= high)
    require(key, value, ok, f"a number in {_interval(low, high, unit, open_low, open_high)}")


def require_time(key: str, value: float, *, positive: bool = False) -> None:
    """A time [s] in [0, MAX_TIME] (``positive``: in (0, MAX_TIME])."""
    require_in(key, value, 0.0, MAX_TIME, "s", open_low=positive)


def require_integer(key: str, value: int, low: int, high: int, what: str = "") -> None:
    """Raises ValueError unless ``value`` is an integer in low..high (``what`` it counts)."""
    ok = isinstance(value, int) and not isinstance(value, bool) and low <= value <= high
    if not ok:
        form = f"an integer {low}..{high} {what}".rstrip()
        raise ValueError(f"{key}: expected {form}, got {value}")


def require_seed(key: str, value: int) -> None:
    """A seed: an integer in 0..MAX_SEED."""
    require_integer(key, value, 0, MAX_SEED)


def require_vector(
    key: str,
    values: Sequence[float],
    lengths: int | tuple[int, ...],
    low: float,
    high: float,
    unit: str = "",
    *,
    form: str = "",
    open_low: bool = False,
) -> None:
    """Raises ValueError unless ``values`` has one of ``lengths`` entries (``form`` names them,
    e.g. ``[x, y, z]``), each a finite number in [low, high] (``open_low``: above ``low``)."""
    lengths = (lengths,) if isinstance(lengths, int) else lengths
    if len(values) not in lengths:
        counts = " or ".join(str(n) for n in lengths)
        shape = f" {form}" if form else ""
        raise ValueError(f"{key}: expected {counts} numbers{shape}, got {list(values)}")
    for i, value in enumerate(values):
        require_in(f"{key}[{i}]", value, low, high, unit, open_low=open_low)


def require_range(
    key: str, values: Sequence[float], low: float, high: float, unit: str = "", *, strict=False
) -> None:
    """Raises ValueError unless ``values`` is [lower, upper], both in [low, high], with
    lower <= upper (``strict``: lower < upper)."""
    require_vector(key, values, 2, low, high, unit, form="[lower, upper]")
    if values[0] > values[1] or (strict and values[0] == values[1]):
        relation = "<" if strict else "<="
        raise ValueError(
            f"{key}: expected [lower, upper] with lower {relation} upper, got {list(values)}"
        )
