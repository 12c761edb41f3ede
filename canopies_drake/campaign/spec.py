"""Campaign specs (``configs/campaigns/*.yaml``): a base scenario, a number of runs, a root
seed and the axes to vary, and what each run draws from them.

.. code-block:: yaml

    scenario: random_row_harvest          # a name under configs/scenarios/ or a YAML path
    runs: 1000
    seed: 2026                            # the root seed (an integer >= 0)
    overrides: [perception=scripted]      # fixed --set overrides, before the axes
    axes:
      - {path: vineyard.random_bunches.seed, integers: [0, 999999]}     # inclusive
      - {path: station.wrist_ft.force_noise_std, uniform: [0.0, 0.2]}
      - {path: station.wrist_ft.bias[2], uniform: [-0.5, 0.5]}         # one list element
      - {path: harvest.perception_timeout, log_uniform: [0.5, 5.0]}
      - {path: velocity_scale, choice: [0.5, 0.75, 1.0]}               # numbers
      - {path: hierarchy, choice_text: [figure10_admittance, figure11_admittance_posture]}

An axis is a scenario path (dotted, as ``--set`` takes it; a trailing ``[k]`` names element k
of a list of numbers, the other elements staying as the base has them) and exactly one
distribution: ``choice`` (numbers, one drawn with equal probability), ``choice_text`` (strings,
likewise), ``uniform: [lo, hi]``, ``log_uniform: [lo, hi]`` (lo > 0; the log is uniform) or
``integers: [lo, hi]`` (both ends included). Numbers and strings take separate keys because the
spec is a typed dataclass (:func:`canopies_drake.config.load_typed`), whose list items have one
type each. Floats are written in YAML 1.1 form: ``1.0e-9``, not ``1e-9`` (a string to YAML).

Seeding: run ``i``'s value of an axis is drawn from ``numpy.random.default_rng(SeedSequence(
seed, spawn_key=(i, c)))`` with ``c = zlib.crc32(path)``: the spawn-indexed child
``SeedSequence(seed).spawn(i + 1)[i]`` of the root and, under it, its child
``.spawn(c + 1)[c]``, built directly. So run ``i``'s parameters depend only on (seed, i, the
axis), not on the number of workers, the engine, the order in which runs finish, the other axes
or their order: adding an axis to a campaign leaves the others' draws as they were.

A run's draw becomes ``--set`` override strings (:func:`run_overrides`), the ones
``canopies-drake run SCENARIO --set ...`` takes, so every run can be replayed exactly (floats
are written with all their digits, in a form YAML reads back as the same float).

Every axis path is checked against the base scenario when the spec is loaded (each end of a
range and each choice applied on its own to the base, then run 0's whole draw), so a bad path or
a value the scenario refuses fails before anything runs, with one line naming the spec file and
the axis.
"""

import dataclasses
import math
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from canopies_drake.config import CONFIGS_DIR, ConfigError, load_typed
from canopies_drake.scenarios import Scenario, load_scenario, scenario_path

CAMPAIGNS_DIR = CONFIGS_DIR / "campaigns"

#: A scenario path: dotted field names, optionally ending in one list index ``[k]``.
_PATH = re.compile(r"^[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*(\[[0-9]+\])?$")
KINDS = ("choice", "choice_text", "uniform", "log_uniform", "integers")


def _finite_range(kind: str, bounds: list, path: str) -> None:
    if len(bounds) != 2:
        raise ValueError(f"{kind}: expected [lo, hi] for {path}, got {bounds}")
    if not all(math.isfinite(b) for b in bounds):
        raise ValueError(f"{kind}: expected finite [lo, hi] for {path}, got {bounds}")
    if bounds[0] > bounds[1]:
        raise ValueError(f"{kind}: expected [lo, hi] with lo <= hi for {path}, got {bounds}")


@dataclass
class Axis:
    """One varied scenario field: its ``path`` and exactly one distribution (module
    docstring). Drawn values are floats (``uniform``, ``log_uniform``), ints (``integers``),
    the listed number (``choice``: an int if written as one) or string (``choice_text``)."""

    path: str = ""
    choice: list[float | int] | None = None
    choice_text: list[str] | None = None
    uniform: list[float] | None = None
    log_uniform: list[float] | None = None
    integers: list[int] | None = None

    @property
    def kind(self) -> str:
        return next(k for k in KINDS if getattr(self, k) is not None)

    @property
    def index(self) -> int | None:
        """The list element the path names (``bias[2]``: 2), or None for a whole field."""
        m = re.search(r"\[([0-9]+)\]$", self.path)
        return int(m.group(1)) if m else None

    @property
    def field_path(self) -> str:
        """The path without its list index."""
        return self.path.split("[")[0]

    def validate(self) -> None:
        if not _PATH.match(self.path):
            raise ValueError(
                f"path: expected a dotted scenario field such as station.wrist_ft.seed or "
                f"station.wrist_ft.bias[2], got {self.path!r}"
            )
        given = [k for k in KINDS if getattr(self, k) is not None]
        if not given:
            raise ValueError(
                f"path: {self.path} has no distribution; expected one of {', '.join(KINDS)}"
            )
        if len(given) > 1:
            raise ValueError(
                f"{given[1]}: {self.path} has {' and '.join(given)}; expected exactly one "
                f"distribution of {', '.join(KINDS)}"
            )
        kind = given[0]
        values = getattr(self, kind)
        if kind in ("choice", "choice_text"):
            if not values:
                raise ValueError(f"{kind}: expected at least one value for {self.path}, got []")
            if kind == "choice" and not all(math.isfinite(v) for v in values):
                raise ValueError(f"choice: expected finite numbers for {self.path}, got {values}")
            return
        _finite_range(kind, values, self.path)
        if kind == "log_uniform" and not values[0] > 0:
            raise ValueError(f"log_uniform: expected 0 < lo <= hi for {self.path}, got {values}")

    def draw(self, rng: np.random.Generator):
        """One value of this axis from ``rng``."""
        kind = self.kind
        if kind in ("choice", "choice_text"):
            values = getattr(self, kind)
            return values[int(rng.integers(len(values)))]
        if kind == "integers":
            lo, hi = self.integers
            return int(rng.integers(lo, hi, endpoint=True))
        if kind == "uniform":
            return float(rng.uniform(*self.uniform))
        lo, hi = self.log_uniform
        return float(np.clip(math.exp(rng.uniform(math.log(lo), math.log(hi))), lo, hi))

    def samples(self) -> list:
        """Values that together exercise the axis's type and range: each choice, or both ends."""
        if self.kind in ("choice", "choice_text"):
            return list(getattr(self, self.kind))
        lo, hi = getattr(self, self.kind)
        cast = int if self.kind == "integers" else float
        return [cast(lo), cast(hi)]


@dataclass
class CampaignSpec:
    """A campaign (module docstring): ``scenario`` (a name under ``configs/scenarios/`` or a
    YAML path), ``runs`` (> 0), the root ``seed`` (>= 0), fixed ``overrides`` (``key=value``,
    as ``--set`` takes them) applied before the axes, and the ``axes``."""

    scenario: str = ""
    runs: int = 0
    seed: int = 0
    overrides: list[str] = field(default_factory=list)
    axes: list[Axis] = field(default_factory=list)

    def validate(self) -> None:
        if not self.scenario:
            raise ValueError("scenario: expected a scenario name or a YAML path")
        if not self.runs > 0:
            raise ValueError(f"runs: expected a number of runs > 0, got {self.runs}")
        if not self.seed >= 0:
            raise ValueError(f"seed: expected an integer >= 0, got {self.seed}")
        paths: set[str] = set()
        for i, axis in enumerate(self.axes):
            # A whole list and one of its elements, or one field twice, would be set twice.
            overlaps = axis.path in paths or (
                axis.field_path in paths
                if axis.index is not None
                else any(p.split("[")[0] == axis.path for p in paths)
            )
            if overlaps:
                raise ValueError(
                    f"axes[{i}].path: {axis.path} is already varied by another axis; each "
                    "field (or list element) may have one axis only"
                )
            paths.add(axis.path)

    def identity(self) -> dict:
        """The spec without ``runs``: what two sessions of one campaign folder must share
        (more runs can be added to a campaign; run i's parameters do not depend on them)."""
        data = dataclasses.asdict(self)
        data.pop("runs")
        return data


def campaign_path(name: str) -> Path:
    """Path of the campaign spec ``name`` under ``configs/campaigns/`` (a file path as is)."""
    path = Path(name)
    if path.suffix in (".yaml", ".yml"):
        return path
    path = CAMPAIGNS_DIR / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CAMPAIGNS_DIR.glob("*.yaml"))
        raise ConfigError(f"{path}: unknown campaign {name!r} (known: {', '.join(known)})")
    return path


# --- values as override text -----------------------------------------------------------------


def yaml_text(value) -> str:
    """``value`` (bool, int, float, str or a list of numbers) as YAML that reads back as the same
    value and type: every float with all its digits and a decimal point (YAML 1.1 reads
    ``1e-09`` as a string; this writes ``1.0e-09``). Raises ValueError on NaN or inf."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"expected a finite number, got {value}")
        text = repr(value)
        if "e" in text:
            mantissa, exponent = text.split("e")
            if "." not in mantissa:
                mantissa += ".0"
            if exponent[0] not in "+-":
                exponent = "+" + exponent
            text = f"{mantissa}e{exponent}"
        elif "." not in text:
            text += ".0"
    elif isinstance(value, str):
        text = yaml.safe_dump([value], default_flow_style=True, width=1 << 30).strip()[1:-1]
    elif isinstance(value, list):
        text = "[" + ", ".join(yaml_text(v) for v in value) + "]"
    else:
        raise TypeError(f"cannot write {value!r} as a scenario value")
    back = yaml.safe_load(text)
    if back != value or type(back) is not type(value):
        raise AssertionError(f"{value!r} written as {text!r} reads back as {back!r}")
    return text


def _field_value(scenario: Scenario, dotted: str):
    """The value of the field ``dotted`` of ``scenario``; ConfigError naming the unknown key."""
    node = scenario
    for part in dotted.split("."):
        if not dataclasses.is_dataclass(node):
            raise ConfigError(f"{dotted}: {part!r} is not a field (what holds it is {node!r})")
        if part not in {f.name for f in dataclasses.fields(node)}:
            known = ", ".join(f.name for f in dataclasses.fields(node))
            raise ConfigError(f"{dotted}: unknown key {part!r} (known keys: {known})")
        node = getattr(node, part)
    return node


# --- draws -----------------------------------------------------------------------------------


def axis_rng(seed: int, run: int, path: str) -> np.random.Generator:
    """The generator of ``path``'s value in run ``run`` (module docstring)."""
    key = (run, zlib.crc32(path.encode()))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def run_parameters(spec: CampaignSpec, run: int) -> dict:
    """Run ``run``'s value of every axis, by path, in the spec's order."""
    return {a.path: a.draw(axis_rng(spec.seed, run, a.path)) for a in spec.axes}


def run_overrides(spec: CampaignSpec, base: Scenario, params: dict) -> list[str]:
    """The ``--set`` strings of a run: the spec's fixed overrides, then one per axis field (the
    axes on elements of one list become one override of the whole list, its other elements as
    in ``base``, the base scenario with the fixed overrides)."""
    out = list(spec.overrides)
    lists: dict[str, list] = {}
    for axis in spec.axes:
        value = params[axis.path]
        if axis.index is None:
            out.append(f"{axis.path}={yaml_text(value)}")
            continue
        if axis.field_path not in lists:
            lists[axis.field_path] = list(_field_value(base, axis.field_path))
            out.append(axis.field_path)  # placeholder: the list's place among the overrides
        lists[axis.field_path][axis.index] = value
    return [f"{o}={yaml_text(lists[o])}" if o in lists else o for o in out]


# --- loading ---------------------------------------------------------------------------------


def _reason(error: ConfigError) -> str:
    """An override error without its ``--set key (over file):`` prefix."""
    return re.sub(r"^--set \S+ \(over [^)]*\): ", "", str(error))


def _check_axis(spec: CampaignSpec, base: Scenario, i: int, axis: Axis, where: str) -> None:
    try:
        value = _field_value(base, axis.field_path)
    except ConfigError as e:
        raise ConfigError(f"{where}: axes[{i}].path: {e}") from None
    if axis.index is not None:
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise ConfigError(
                f"{where}: axes[{i}].path: {axis.path}: [k] needs a list of numbers, "
                f"but {axis.field_path} is {value!r}"
            )
        if axis.index >= len(value):
            raise ConfigError(
                f"{where}: axes[{i}].path: {axis.path}: index out of range, "
                f"{axis.field_path} has {len(value)} elements"
            )
    for sample in axis.samples():
        overrides = run_overrides(dataclasses.replace(spec, axes=[axis]), base, {axis.path: sample})
        try:
            load_scenario(spec.scenario, overrides)
        except ConfigError as e:
            raise ConfigError(
                f"{where}: axes[{i}] ({axis.kind} {yaml_text(sample)}): {_reason(e)}"
            ) from None


def check_against_scenario(spec: CampaignSpec, where: str) -> Scenario:
    """Raises ConfigError (naming ``where``) unless the base scenario loads with the fixed
    overrides, every axis path is a field of it, every sample of every axis is a value it
    accepts, and run 0's whole draw loads. Returns the base scenario (fixed overrides applied)."""
    from canopies_drake.campaign.results import RESULT_COLUMNS

    try:
        base = load_scenario(spec.scenario, spec.overrides)
    except ConfigError as e:
        raise ConfigError(f"{where}: scenario {spec.scenario}: {_reason(e)}") from None
    for i, axis in enumerate(spec.axes):
        if axis.path in RESULT_COLUMNS:
            raise ConfigError(f"{where}: axes[{i}].path: {axis.path} is a result column name")
        _check_axis(spec, base, i, axis, where)
    try:
        load_scenario(spec.scenario, run_overrides(spec, base, run_parameters(spec, 0)))
    except ConfigError as e:
        raise ConfigError(f"{where}: run 0's parameters: {_reason(e)}") from None
    return base


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def load_campaign(name: str | Path, *, runs: int | None = None) -> CampaignSpec:
    """Loads and checks the campaign spec ``name`` (a name under ``configs/campaigns/`` or a
    path); ``runs`` replaces the spec's. A scenario given as a path is made absolute, so that
    workers (and the replay commands) find it from any directory. Raises ConfigError, one line
    naming the file, the key and the expected form."""
    path = campaign_path(str(name))
    try:
        spec = load_typed(CampaignSpec, path)
    except ConfigError as e:
        # PyYAML reads YAML 1.1, where 1e-9 (no point) is a string.
        m = re.search(r"expected a number, got '([^']*)'", str(e))
        if m and _is_float(m.group(1)):
            hint = "YAML reads it as a string; write it with a point: 1.0e-9"
            raise ConfigError(f"{e} ({hint})") from None
        raise
    if runs is not None:
        if not runs > 0:
            raise ConfigError(f"--runs: expected a number of runs > 0, got {runs}")
        spec.runs = runs
    if Path(spec.scenario).suffix in (".yaml", ".yml"):
        try:
            spec.scenario = str(scenario_path(spec.scenario).resolve(strict=True))
        except OSError:
            raise ConfigError(f"{path}: scenario: {spec.scenario}: no such file") from None
    check_against_scenario(spec, str(path))
    return spec


def spec_yaml(spec: CampaignSpec) -> str:
    """The spec as YAML that :func:`load_campaign` reads back (unset distributions left out)."""
    data = dataclasses.asdict(spec)
    data["axes"] = [{k: v for k, v in a.items() if v is not None} for a in data["axes"]]
    return yaml.safe_dump(data, sort_keys=False)
