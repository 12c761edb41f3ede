"""Typed YAML loading with errors that name the file, the key and the expected form.

Configs are plain dataclasses loaded with ``pydrake.common.yaml.yaml_load_typed`` (unknown keys
rejected). Before Drake builds the dataclass, the raw YAML is checked against the schema here so
that a mistake is reported as ``<file>: <key.path>: expected <form>, got <value>`` rather than as
a bare conversion error. After loading, every dataclass that defines ``validate()`` is asked to
check its semantics (limits ordered, sizes right); it raises ``ValueError`` naming the key
relative to itself and this module prefixes the file and the path (or, when the ``--set``
overrides made the config invalid, the ``--set`` argument at fault).

A number in a config is finite: after a dataclass's ``validate()`` (whose own message, with the
field's range, comes first), NaN and ±inf are refused in its fields, except in those it names
in its class attribute ``INFINITE_OK`` (a joint without a limit). A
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

import yaml
from pydrake.common.yaml import yaml_load_typed

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIGS_DIR = REPO_ROOT / "configs"


class ConfigError(ValueError):
    """A config file or override is missing, malformed or inconsistent."""


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's floats: ``1e9`` and ``1E-9`` are numbers."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def parse_yaml(text: str):
    """The data of YAML ``text`` (a ``--set`` value) with Drake's loader's numbers: ``1e9`` is
    a float. Raises yaml.YAMLError."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader: plain data only


def _describe(tp) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        (inner, *_) = typing.get_args(tp) or (typing.Any,)
        return f"a list of {_describe(inner)}"
    if origin is dict:
        _, value = typing.get_args(tp)
        return f"a mapping of names to {_describe(value)}"
    if dataclasses.is_dataclass(tp):
        keys = ", ".join(f.name for f in dataclasses.fields(tp))
        return f"a mapping with keys {{{keys}}}"
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(
        tp, str(tp)
    )


def _check(tp, value, path: str) -> None:
    """Raises ConfigError if raw YAML ``value`` cannot be read as type ``tp``."""
    where = path or "(top level)"
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return
        tp, origin = args[0], typing.get_origin(args[0])
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected {_describe(tp)}, got {value!r}")
        hints = typing.get_type_hints(tp)
        for key, item in value.items():
            if key not in hints:
                known = ", ".join(hints)
                raise ConfigError(f"{_join(path, key)}: unknown key (known keys: {known})")
            _check(hints[key], item, _join(path, key))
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
    """(path, value) of the floats of a field: itself, its lists' and its mappings' items (a
    dataclass among them is validated on its own)."""
    if isinstance(value, float):
        yield where, value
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
        raw = yaml.safe_load(filename.read_text()) or {}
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
        return yaml_load_typed(schema=schema, data=yaml.safe_dump(data), defaults=base)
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
    """Serialises a config dataclass to YAML that ``load_typed`` reads back."""
    return yaml.safe_dump(dataclasses.asdict(obj), sort_keys=False)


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
