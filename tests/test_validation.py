"""Every numeric field of the configs refuses bad numbers: the walk below sets each one of the
scenario, robot and controller schemas (nested configs, Drake's config structs, lists of numbers,
lists of configs, an optional number left unset) to NaN, inf, a negative and a huge value in
turn, and each is refused with one line that names the key and the expected form, unless
:data:`ALLOWED` says why that value is legitimate there."""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
import re
import types
import typing

import pytest

from canopies_drake import perception_config
from canopies_drake.config import (
    ConfigError,
    Tagged,
    dump_yaml,
    load_typed,
    read_yaml,
    schema_fields,
    to_yaml,
    variant_alternatives,
)
from canopies_drake.controller_config import ControllerConfig, load_controller_config
from canopies_drake.experiment_config import Push
from canopies_drake.robot_config import ObstacleConfig, RobotConfig, load_robot_config
from canopies_drake.scenarios import Scenario, load_scenario, scenario_path
from canopies_drake.validation import (
    require_in,
    require_integer,
    require_range,
    require_vector,
)

BASE = "home_pose"  # a hold scenario with listed bunches: every experiment's fields are checked

#: Bad values per kind of field. "huge" is far beyond any quantity here, not beyond a float.
BAD = {
    float: {"nan": math.nan, "inf": math.inf, "negative": -1.0, "huge": 1e12},
    int: {"negative": -1, "huge": 10**12},
}
BAD[type(None)] = BAD[float]  # an optional number left unset (a camera's center_x)

#: Values that are accepted, by path pattern (``[*]`` any index, ``*`` any key), and why.
ALLOWED = {
    "initial_base_pose[*]": ({"negative"}, "a pose: x, y and yaw take either sign"),
    "station.wrist_ft.bias[*]": ({"negative"}, "a sensor bias has either sign"),
    "vineyard.post_xs[*]": ({"negative"}, "x along the row, either side of W's origin"),
    "vineyard.post_y": ({"negative"}, "y of the posts in W"),
    "vineyard.cane_y": ({"negative"}, "y of the cane in W"),
    "vineyard.bunches[*].peduncle_top[*]": ({"negative"}, "x and y of a peduncle in W"),
    "vineyard.random_bunches.x_range[*]": ({"negative"}, "x along the row"),
    "vineyard.viewpoint[*]": ({"negative"}, "the head camera's optical centre in W"),
    "harvest.views[*][*]": ({"negative"}, "azimuth and elevation of a view, within ±90°"),
    "harvest.wrist_camera_T[*]": ({"negative"}, "the camera's offset in the TCP frame"),
    "harvest.box_*_B[*]": ({"negative"}, "a point in the base frame"),
    "harvest.head_position[*]": ({"negative"}, "head pan and tilt, within ±π"),
    "lab.pushes[*].*_W[*]": ({"negative"}, "a force, torque or point in W"),
    # The robot.
    "joints[*].position[*]": (
        {"negative", "huge", "inf"},
        "a joint's limits: the lower one negative; ±inf (or huge) is no limit (INFINITE_OK)",
    ),
    "joints[*].velocity[*]": ({"negative", "huge", "inf"}, "as for the position limits"),
    "base.*[*]": ({"negative"}, "the base's lower limits"),
    "home.*": ({"negative"}, "a joint's home position, within its limits"),
    "safety.points[*].offset[*]": ({"negative"}, "an offset in the point's frame"),
    "safety.walls[*].plane[*][*]": ({"negative"}, "a point of the plane in its frame"),
}

#: Items put first in lists of the base files, so that the walk (which takes the first item of
#: a list of configs) reaches fields those files leave empty.
TEMPLATES = {
    Scenario: {
        ("lab", "pushes"): [dataclasses.asdict(Push(0.5, 1.0, toward_W=[0.4, -0.3, 1.2]))],
        ("harvest", "head_position"): [0.0, 0.3],
    },
    RobotConfig: {
        ("safety", "obstacles"): [
            dataclasses.asdict(
                ObstacleConfig(name="box", kind="box", frame="base_link", size=[0.5, 0.5, 0.4])
            )
        ]
    },
    ControllerConfig: {},
}


def _pattern(pattern: str) -> re.Pattern:
    text = re.escape(pattern).replace(r"\[\*\]", r"\[\d+\]").replace(r"\*", r"[A-Za-z_0-9]+")
    return re.compile(f"^{text}$")


def allowed(path: str, kind: str) -> bool:
    return any(kind in kinds and _pattern(p).match(path) for p, (kinds, _) in ALLOWED.items())


def dotted(parts) -> str:
    text = ""
    for p in parts:
        text += f"[{p}]" if isinstance(p, int) else (f".{p}" if text else p)
    return text


def leaves(node, parts=()):
    """(path parts, value) of every number (and unset value) in plain data ``node``; one item of
    a list of mappings (they share a schema), every item of a list of numbers; a tagged value's
    (a Drake variant's alternative) as its field's."""
    if isinstance(node, Tagged):
        yield from leaves(node.value, parts)
    elif node is None:
        yield parts, node
    elif isinstance(node, dict):
        for key, value in node.items():
            yield from leaves(value, (*parts, key))
    elif isinstance(node, list):
        items = node[:1] if node and isinstance(node[0], dict) else node
        for i, item in enumerate(items):
            yield from leaves(item, (*parts, i))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield parts, node


#: The camera fields that validation pins to one value (each refuses any other, which the walk
#: checks where it reaches them): the walk need not reach the numbers inside them one by one.
PINNED = set(perception_config.PINNED)


def numeric_fields(schema, prefix="") -> set[str]:
    """Dotted paths (``[*]`` for list items, ``*`` for mapping keys) of the numeric fields of
    config ``schema`` (a dataclass or a Drake struct), from its type hints or ``__fields__``;
    a variant's alternatives' fields are its own."""

    def walk(tp, path):
        origin = typing.get_origin(tp)
        alternatives = variant_alternatives(tp)
        if alternatives is not None:
            return set().union(*(walk(a, path) for a in alternatives))
        if origin in (typing.Union, types.UnionType):  # optional
            (tp,) = (a for a in typing.get_args(tp) if a is not type(None))
            return walk(tp, path)
        fields = schema_fields(tp)
        if fields is not None:
            return set().union(
                *(walk(t, f"{path}.{k}") for k, t in fields.items() if k not in PINNED)
            )
        if origin is list:
            return walk(typing.get_args(tp)[0], f"{path}[*]")
        if origin is dict:
            return walk(typing.get_args(tp)[1], f"{path}.*")
        return {path.lstrip(".")} if tp in (int, float) else set()

    return walk(schema, prefix)


def base_data(schema) -> dict:
    """The base config of ``schema`` as plain data, TEMPLATES put in (a fresh copy)."""
    return copy.deepcopy(_base_data(schema))


@functools.cache
def _base_data(schema) -> dict:
    base = {
        Scenario: lambda: load_scenario(BASE),
        RobotConfig: load_robot_config,
        ControllerConfig: load_controller_config,
    }[schema]()
    data = _with_unset(schema, read_yaml(to_yaml(base)))
    for (section, key), items in TEMPLATES[schema].items():
        data[section][key] = items + data[section][key]
    return data


def _with_unset(tp, data):
    """``data`` with the optional fields that Drake's writer leaves out (unset) put in as None,
    so that the walk sets them too."""
    if isinstance(data, Tagged):
        (tp,) = (a for a in variant_alternatives(tp) if a.__name__ == data.tag)
        return Tagged(data.tag, _with_unset(tp, data.value))
    fields = schema_fields(tp)
    if fields is not None and isinstance(data, dict):
        for key, hint in fields.items():
            optional = type(None) in typing.get_args(hint)
            if key not in data and optional and variant_alternatives(hint) is None:
                data[key] = None
            elif key in data:
                data[key] = _with_unset(hint, data[key])
    elif typing.get_origin(tp) is list and isinstance(data, list):
        return [_with_unset(typing.get_args(tp)[0], item) for item in data]
    return data


def cases(schema):
    for parts, value in leaves(base_data(schema)):
        for kind, bad in BAD[type(value)].items():
            yield pytest.param(schema, parts, kind, bad, id=f"{dotted(parts)}={kind}")


def _normalized(path: str) -> str:
    """``path`` with list indices as ``[*]`` and the keys of ``home`` as ``*``."""
    path = re.sub(r"\[\d+\]", "[*]", path)
    return re.sub(r"^home\.[a-z_0-9]+$", "home.*", path)


@pytest.mark.parametrize("schema", [Scenario, RobotConfig, ControllerConfig], ids=str)
def test_the_walk_reaches_every_numeric_field_of_the_schema(schema):
    data = base_data(schema)
    walked = {_normalized(dotted(parts)) for parts, _ in leaves(data)}
    missing = numeric_fields(schema) - walked
    assert not missing, f"fill these in TEMPLATES: {sorted(missing)}"


def _yaml(value) -> str:
    return dump_yaml(value, default_flow_style=True, width=10**6).removesuffix("\n...\n")


def _set(data: dict, parts, value) -> dict:
    node = data
    for p in parts[:-1]:
        node = node[p].value if isinstance(node[p], Tagged) else node[p]
    node = node.value if isinstance(node, Tagged) else node
    node[parts[-1]] = value
    return data


def _cut(data: dict, parts) -> int:
    """How many of ``parts`` an override names: up to the first list, or to a tagged value (a
    variant is given whole, with its tag)."""
    node = data
    for i, p in enumerate(parts):
        if isinstance(p, int):
            return i
        node = node[p]
        if isinstance(node, Tagged):
            return i + 1
    return len(parts)


def _load(schema, parts, bad, tmp_path):
    """(prefix, load): ``load()`` loads the base with the leaf at ``parts`` set to ``bad``,
    and an error it raises must start with ``prefix``, the --set argument or the file."""
    if schema is Scenario:
        # Through --set, as a user gives it: the first list on the path is replaced whole.
        cut = _cut(base_data(schema), parts)
        value = _set(base_data(schema), parts, bad)
        for p in parts[:cut]:
            value = value[p]
        key = dotted(parts[:cut])
        override = f"{key}={_yaml(value).strip()}"
        prefix = f"--set {key} (over {scenario_path(BASE)}): "
        return prefix, lambda: load_scenario(BASE, [override])
    path = tmp_path / "config.yaml"
    path.write_text(dump_yaml(_set(base_data(schema), parts, bad)))
    return f"{path}: ", lambda: load_typed(schema, path)


@pytest.mark.parametrize(
    "schema, parts, kind, bad",
    [*cases(Scenario), *cases(RobotConfig), *cases(ControllerConfig)],
)
def test_each_numeric_field_refuses_nan_inf_negative_and_huge_in_one_line(
    schema, parts, kind, bad, tmp_path
):
    prefix, load = _load(schema, parts, bad, tmp_path)
    path = dotted(parts)
    try:
        load()
    except ConfigError as e:
        message = str(e)
    else:
        assert allowed(path, kind), f"{path} = {bad} is accepted and not in ALLOWED"
        return
    assert "\n" not in message and message.startswith(prefix), message
    # Every name on the path, in order, in the key the message names (a consistency check
    # names the key it checks and, in its form, the other key: bunches and post_xs).
    names = [p for p in parts if isinstance(p, str)]
    key = message.removeprefix(prefix).split(": ")[0]
    named = re.search(".*".join(re.escape(n) for n in names), key) or (
        re.escape(names[0]) in key and names[-1] in message
    )
    assert named, (names, message)
    assert "expected" in message and "got" in message, message


def test_the_allow_list_is_used():
    """No entry of ALLOWED is stale: each matches a walked path."""
    paths = [dotted(parts) for schema in TEMPLATES for parts, _ in leaves(base_data(schema))]
    for pattern in ALLOWED:
        assert any(_pattern(pattern).match(p) for p in paths), pattern


# --- the helpers ------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, -0.1, 2.1])
def test_require_in_refuses_non_finite_and_out_of_range(value):
    with pytest.raises(ValueError, match=r"^k: expected a number in \[0, 2\] m, got "):
        require_in("k", value, 0.0, 2.0, "m")
    require_in("k", 2.0, 0.0, 2.0, "m")


def test_the_helpers_name_the_key_and_the_form():
    with pytest.raises(ValueError, match=r"^k: expected a number in \(0, 1\], got 0\.0$"):
        require_in("k", 0.0, 0.0, 1.0, open_low=True)
    with pytest.raises(ValueError, match=r"^n: expected an integer 1\.\.5 runs, got True$"):
        require_integer("n", True, 1, 5, "runs")
    with pytest.raises(ValueError, match=r"^p: expected 3 numbers \[x, y, z\], got \[1\.0\]$"):
        require_vector("p", [1.0], 3, -1, 1, form="[x, y, z]")
    with pytest.raises(ValueError, match=r"^p\[1\]: expected a number in \[-1, 1\] m, got nan$"):
        require_vector("p", [0.0, math.nan, 0.0], 3, -1, 1, "m")
    with pytest.raises(ValueError, match=r"^r: expected \[lower, upper\] with lower < upper"):
        require_range("r", [1.0, 1.0], 0, 2, strict=True)
