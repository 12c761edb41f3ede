"""Typed YAML loading with errors that name the file, the key and the expected form.

Configs are plain dataclasses loaded with ``pydrake.common.yaml.yaml_load_typed`` (unknown keys
rejected); their fields may be Drake's own config structs (``SimulatorConfig``, ``CameraConfig``:
pybind classes that list their fields in ``__fields__``), whose variant fields name their
alternative with a YAML tag (``focal: !FovDegrees {x: 69}``). Before Drake builds the dataclass,
the raw YAML is checked against the schema here so that a mistake is reported as
``<file>: <key.path>: expected <form>, got <value>`` rather than as a bare conversion error.
After loading, every dataclass that defines ``validate()`` is asked to check its semantics
(limits ordered, sizes right; a Drake struct is checked by the dataclass that holds it); it
raises ``ValueError`` naming the key relative to itself and this module prefixes the file and
the path (or, when the ``--set`` overrides made the config invalid, the ``--set`` argument at
fault).

A number in a config is finite: after a dataclass's ``validate()`` (whose own message, with the
field's range, comes first), NaN and ±inf are refused in its fields (a Drake struct's too),
except in those it names in its class attribute ``INFINITE_OK`` (a joint without a limit). A
``--set`` value is read with YAML 1.2's floats (``1e9``, ``1E-9``), as Drake's loader reads
them; PyYAML's YAML 1.1 takes them for strings, and so does this module in a file, where such a
number is refused with one line (the campaign spec's hint depends on it).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import types
import typing
from pathlib import Path

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.geometry import Rgba

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIGS_DIR = REPO_ROOT / "configs"


class ConfigError(ValueError):
    """A config file or override is missing, malformed or inconsistent."""


@dataclasses.dataclass(frozen=True)
class Tagged:
    """A YAML value with a local tag, ``!FovDegrees {x: 69}``: the alternative ``tag`` (a class
    name) of a variant field, holding ``value`` (plain data)."""

    tag: str
    value: object

    def __repr__(self) -> str:
        return f"!{self.tag} {self.value!r}"


class _FileLoader(yaml.SafeLoader):
    """PyYAML's safe loader (YAML 1.1 numbers) that reads local tags as :class:`Tagged`."""


def _construct_tagged(loader: yaml.SafeLoader, tag: str, node: yaml.Node) -> Tagged:
    if isinstance(node, yaml.MappingNode):
        return Tagged(tag, loader.construct_mapping(node, deep=True))
    if isinstance(node, yaml.SequenceNode):
        return Tagged(tag, loader.construct_sequence(node, deep=True))
    return Tagged(tag, loader.construct_scalar(node))


_FileLoader.add_multi_constructor("!", _construct_tagged)


class _Loader(_FileLoader):
    """:class:`_FileLoader` with YAML 1.2's floats: ``1e9`` and ``1E-9`` are numbers."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def parse_yaml(text: str):
    """The data of YAML ``text`` (a ``--set`` value) with Drake's loader's numbers: ``1e9`` is
    a float; tagged values are :class:`Tagged`. Raises yaml.YAMLError."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader: plain data only


def read_yaml(text: str):
    """The data of a config file's YAML ``text``, as :func:`load_typed` checks it: YAML 1.1
    numbers (``1e9`` is a string), tagged values as :class:`Tagged`. Raises yaml.YAMLError."""
    return yaml.load(text, Loader=_FileLoader)  # a SafeLoader: plain data only


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper that writes :class:`Tagged` values with their tag."""


def _represent_tagged(dumper: yaml.SafeDumper, value: Tagged) -> yaml.Node:
    tag = f"!{value.tag}"
    if isinstance(value.value, dict):
        return dumper.represent_mapping(tag, value.value)
    if isinstance(value.value, list):
        return dumper.represent_sequence(tag, value.value)
    return dumper.represent_scalar(tag, str(value.value))


_Dumper.add_representer(Tagged, _represent_tagged)


def dump_yaml(data, **options) -> str:
    """YAML text of plain ``data`` (``Tagged`` values with their tag)."""
    return yaml.dump(data, Dumper=_Dumper, **options)


def schema_fields(tp) -> dict[str, typing.Any] | None:
    """{name: type} of the fields of a config schema ``tp``: a dataclass's, or those of a Drake
    config struct (a pybind class listing them in ``__fields__``); None for other types."""
    if dataclasses.is_dataclass(tp):
        return typing.get_type_hints(tp)
    fields = getattr(tp, "__fields__", None)
    if isinstance(fields, tuple) and all(hasattr(f, "name") for f in fields):
        return {f.name: f.type for f in fields}
    return None


def variant_alternatives(tp) -> list | None:
    """The alternatives of a variant field's type ``tp`` (a Union of two or more non-None
    types, as Drake's config structs have), None for other types (an Optional included)."""
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return None
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    return args if len(args) > 1 else None


def _describe(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        (inner, *_) = typing.get_args(tp) or (typing.Any,)
        return f"a list of {_describe(inner)}"
    if origin is dict:
        _, value = typing.get_args(tp)
        return f"a mapping of names to {_describe(value)}"
    alternatives = variant_alternatives(tp)
    if alternatives is not None:
        forms = [
            f"!{a.__name__} {{{', '.join(schema_fields(a))}}}"
            if schema_fields(a) is not None
            else _describe(a)
            for a in alternatives
        ]
        return f"one of {', '.join(forms)}"
    fields = schema_fields(tp)
    if fields is not None:
        return f"a mapping with keys {{{', '.join(fields)}}}"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, str(tp)
    )


def _check(tp, value, path: str) -> None:
    """Raises ConfigError if raw YAML ``value`` cannot be read as type ``tp``.

    A variant field (a Union of Drake's config structs) takes a tagged value naming its
    alternative (``!FovDegrees {x: 69}``); untagged, only an empty mapping, which Drake reads as
    the first alternative (``rotation: {}``, the identity), so that ``focal.x=60`` cannot
    silently turn a field of view into a focal length in pixels."""
    where = path or "(top level)"
    alternatives = variant_alternatives(tp)
    if alternatives is not None:
        if isinstance(value, Tagged):
            match = [a for a in alternatives if getattr(a, "__name__", None) == value.tag]
            if not match:
                raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
            _check(match[0], value.value, path)
            return
        if value == {} or not isinstance(value, dict):
            # Drake reads an untagged value as the first alternative that takes it.
            scalars = [a for a in alternatives if a in (float, int, bool, str)]
            _check(scalars[0] if scalars and value != {} else alternatives[0], value, path)
            return
        raise ConfigError(f"{where}: expected {_describe(tp)} (tagged), got {value!r}")
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return
        tp, origin = args[0], typing.get_origin(args[0])
    fields = schema_fields(tp)
    if fields is not None:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        for key, item in value.items():
            if key not in fields:
                known = ", ".join(fields)
                raise ConfigError(f"{_join(path, key)}: unknown key (known keys: {known})")
            _check(fields[key], item, _join(path, key))
            if not dataclasses.is_dataclass(tp):
                _check_drake_field(tp, key, item, _join(path, key))
        return
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        (inner, *_) = typing.get_args(tp)
        for i, item in enumerate(value):
            _check(inner, item, f"{where}[{i}]")
        return
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        _, inner = typing.get_args(tp)
        for key, item in value.items():
            _check(inner, item, _join(path, str(key)))
        return
    ok = {
        float: isinstance(value, (int, float)) and not isinstance(value, bool),
        int: isinstance(value, int) and not isinstance(value, bool),
        bool: isinstance(value, bool),
        str: isinstance(value, str),
    }.get(tp, True)
    if not ok:
        raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
    if tp is float and isinstance(value, int) and abs(value) > 1e308:  # no float holds it
        raise ConfigError(f"{where}: expected a finite number, got {value!r}")


#: Ranges of Drake struct fields that Drake's loader checks with a message of its own, naming
#: no key: {(struct, field): (low, high)} for each of its numbers.
_DRAKE_RANGES = {(Rgba, "rgba"): (0.0, 1.0)}


def _check_drake_field(tp, key: str, value, where: str) -> None:
    """Raises ConfigError if raw ``value`` of field ``key`` of Drake struct ``tp`` is out of the
    range its C++ type takes: an int beyond 32 bits, a number outside :data:`_DRAKE_RANGES`."""
    hint = schema_fields(tp)[key]
    if hint is int and isinstance(value, int) and not -(2**31) <= value < 2**31:
        raise ConfigError(f"{where}: expected a 32-bit integer, got {value!r}")
    if (tp, key) not in _DRAKE_RANGES:
        return
    low, high = _DRAKE_RANGES[tp, key]
    for i, item in enumerate(value if isinstance(value, list) else [value]):
        number = isinstance(item, (int, float)) and not isinstance(item, bool)
        if number and not low <= item <= high:
            at = f"{where}[{i}]" if isinstance(value, list) else where
            raise ConfigError(f"{at}: expected a number in [{low:g}, {high:g}], got {item!r}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _validate(obj, path: str) -> None:
    if not dataclasses.is_dataclass(obj):
        return
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        items = enumerate(value) if isinstance(value, list) else [(None, value)]
        for i, item in items:
            _validate(item, _join(path, f.name) + ("" if i is None else f"[{i}]"))
    if hasattr(obj, "validate"):
        try:
            obj.validate()
        except ValueError as e:
            raise ConfigError(f"{_join(path, str(e)) if path else e}") from None
    allowed = getattr(type(obj), "INFINITE_OK", ())
    for f in dataclasses.fields(obj):
        for where, value in _numbers(getattr(obj, f.name), _join(path, f.name)):
            if not (math.isfinite(value) or (f.name in allowed and math.isinf(value))):
                raise ConfigError(f"{where}: expected a finite number, got {value}")


def _numbers(value, where: str):
    """(path, value) of the floats of a field: itself, its lists', its mappings' and a Drake
    config struct's items (a dataclass among them is validated on its own)."""
    fields = None if dataclasses.is_dataclass(value) else schema_fields(type(value))
    if isinstance(value, float):
        yield where, value
    elif fields is not None:
        for key in fields:
            yield from _numbers(getattr(value, key), _join(where, key))
    elif isinstance(value, np.ndarray) and value.dtype.kind == "f":
        for i, item in enumerate(value.flat):
            yield f"{where}[{i}]", float(item)
    elif isinstance(value, list):
        for i, item in enumerate(value):
            yield from _numbers(item, f"{where}[{i}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _numbers(item, _join(where, str(key)))


def load_typed(schema, filename: str | Path, *, defaults=None, overrides: list[str] = ()):
    """Loads ``filename`` (then each ``key.path=value`` override) into dataclass ``schema``.

    Returns the validated dataclass. Raises ConfigError naming the file and the key on a missing
    file, invalid YAML, an unknown key, a wrong type, or a failed ``validate()``; an override
    that makes the config invalid is named instead of the file (:func:`_blame`).
    """
    filename = Path(filename)
    if not filename.is_file():
        raise ConfigError(f"{filename}: no such config file")
    try:
        raw = read_yaml(filename.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{filename}: not valid YAML: {e}") from None
    try:
        _check(schema, raw, "")
        result = yaml_load_typed(
            schema=schema, filename=str(filename), defaults=defaults or schema()
        )
    except (ConfigError, RuntimeError, TypeError, ValueError, AssertionError) as e:
        raise ConfigError(f"{filename}: {e}") from None
    results = [result]
    for override in overrides:
        results.append(apply_override(schema, results[-1], override, source=str(filename)))
    try:
        _validate(results[-1], "")
    except ConfigError as e:
        raise ConfigError(_blame(e, results, overrides, filename)) from None
    return results[-1]


def _blame(error: ConfigError, results: list, overrides, filename: Path) -> str:
    """``error`` of the final config, prefixed with its cause: the file if the file alone has
    that error, else the first override after which it appears (``results[k]`` is the config
    after ``k`` overrides). Only called on failure: it validates the configs before."""
    culprit = next(
        (k for k, result in enumerate(results[:-1]) if _error_of(result) == str(error)),
        len(results) - 1,
    )
    if culprit == 0:
        return f"{filename}: {error}"
    key = overrides[culprit - 1].partition("=")[0].strip()
    return f"--set {key} (over {filename}): {error}"


def _error_of(config) -> str | None:
    try:
        _validate(config, "")
    except ConfigError as e:
        return str(e)
    return None


def apply_override(schema, base, override: str, source: str = "--set"):
    """Applies one ``dotted.key=value`` override (value in YAML syntax) to ``base``."""
    key, sep, text = override.partition("=")
    parts = key.strip().split(".")
    if not sep or not all(parts):
        raise ConfigError(f"--set {override!r}: expected key.path=value")
    try:
        value = parse_yaml(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: value is not valid YAML: {e}") from None
    data: dict = {}
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    try:
        _check(schema, data, "")
        return yaml_load_typed(schema=schema, data=dump_yaml(data), defaults=base)
    except (ConfigError, RuntimeError, TypeError, ValueError, AssertionError) as e:
        raise ConfigError(f"--set {key} (over {source}): {e}") from None


def check_interval(name: str, interval: list[float]) -> None:
    """Raises ValueError unless ``interval`` is ``[lower, upper]`` with lower <= upper."""
    if len(interval) != 2 or any(math.isnan(v) for v in interval):
        raise ValueError(f"{name}: expected [lower, upper], got {interval}")
    if interval[0] > interval[1]:
        raise ValueError(
            f"{name}: expected [lower, upper] with lower <= upper, got lower {interval[0]} > "
            f"upper {interval[1]}"
        )


def to_yaml(obj) -> str:
    """Serialises a config dataclass (Drake's config structs in it included) to YAML that
    ``load_typed`` reads back: Drake's ``yaml_dump_typed``, with every variant's value tagged
    (Drake leaves the first alternative untagged, which :func:`_check` refuses)."""
    data = parse_yaml(yaml_dump_typed(obj))
    return dump_yaml(_tag_variants(type(obj), data), sort_keys=False, default_flow_style=None)


def _tag_variants(tp, data):
    """Plain ``data`` of type ``tp`` with each untagged mapping of a variant field tagged with
    the variant's first alternative, the one Drake reads it as."""
    alternatives = variant_alternatives(tp)
    if alternatives is not None:
        if isinstance(data, dict) and data:
            return Tagged(alternatives[0].__name__, _tag_variants(alternatives[0], data))
        if isinstance(data, Tagged):
            match = next(a for a in alternatives if getattr(a, "__name__", None) == data.tag)
            return Tagged(data.tag, _tag_variants(match, data.value))
        return data
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType) and data is not None:
        return _tag_variants(next(a for a in typing.get_args(tp) if a is not type(None)), data)
    fields = schema_fields(tp)
    if fields is not None and isinstance(data, dict):
        return {k: _tag_variants(fields[k], v) if k in fields else v for k, v in data.items()}
    if origin in (list, tuple) and isinstance(data, list):
        (inner, *_) = typing.get_args(tp)
        return [_tag_variants(inner, item) for item in data]
    if origin is dict and isinstance(data, dict):
        _, inner = typing.get_args(tp)
        return {k: _tag_variants(inner, v) for k, v in data.items()}
    return data


def add_overrides_argument(parser: argparse.ArgumentParser) -> None:
    """Adds ``--set KEY=VALUE`` (repeatable, into ``overrides``), as every command here has."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario field (YAML value)",
    )
