"""docs/model.md states the code's defaults, and names only files that exist.

The page's tables headed ``field | default | meaning`` are parsed and every row is
checked against the scenario models' own defaults (reached from ``mission.Scenario``,
so the test follows the models wherever they live); every field of every model must
appear in some row, so that a new field cannot go undocumented either. The transition
table, the policy parameters and the plain ranges of the bounds table are checked the
same way.
"""

from __future__ import annotations

import re
import types
import typing
from pathlib import Path
from typing import Any

import pytest
import yaml
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from mission import Scenario
from policies import registry

ROOT = Path(__file__).resolve().parent.parent
MODEL_DOC = ROOT / "docs" / "model.md"


def _tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """Every Markdown table of ``text`` as (header cells, body rows of cells)."""

    def cells(line: str) -> list[str]:
        return [c.strip() for c in line.strip().strip("|").split("|")]

    tables, block = [], []
    for line in [*text.splitlines(), ""]:
        if line.lstrip().startswith("|"):
            block.append(line)
            continue
        if len(block) >= 2:
            tables.append((cells(block[0]), [cells(row) for row in block[2:]]))
        block = []
    return tables


def _rows(header: list[str]) -> list[list[str]]:
    found = [rows for head, rows in _tables(MODEL_DOC.read_text()) if head[: len(header)] == header]
    return [row for rows in found for row in rows]


def _code(cell: str) -> str | None:
    """The text of a cell that is one backticked literal, else None."""
    match = re.fullmatch(r"`([^`]*)`", cell)
    return None if match is None else match.group(1)


# a field cell is one backticked path; a path without backticks is left as written,
# so that resolve() reports it
DEFAULT_ROWS = [(_code(r[0]) or r[0], r[1]) for r in _rows(["field", "default", "meaning"])]


# -- following a dotted path through the models ---------------------------------------


def _strip(annotation: Any) -> Any:
    """``annotation`` without ``Annotated`` and without ``| None``."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            (annotation,) = [a for a in typing.get_args(annotation) if a is not type(None)]
        else:
            return annotation


def _model(annotation: Any) -> type[BaseModel] | None:
    inner = _strip(annotation)
    return inner if isinstance(inner, type) and issubclass(inner, BaseModel) else None


def _item(annotation: Any, container: type) -> Any:
    inner = _strip(annotation)
    assert typing.get_origin(inner) is container, f"{annotation} is not a {container.__name__}"
    return typing.get_args(inner)[-1]


def resolve(path: str) -> tuple[type[BaseModel], str, FieldInfo]:
    """The model class, field name and field of a documented path.

    ``a.b`` is field ``b`` of the model of field ``a``; ``a[].b`` a field of the items of
    list ``a``; ``a.<key>.b`` a field of the values of mapping ``a``.
    """
    current: Any = Scenario
    found = None
    for segment in path.split("."):
        if segment.startswith("<"):
            current = _item(current, dict)
            continue
        model = _model(current)
        assert model is not None, f"{path}: {segment!r} is not inside a model"
        name = segment.removesuffix("[]")
        assert name in model.model_fields, f"{path}: {model.__name__} has no field {name!r}"
        field = model.model_fields[name]
        found = (model, name, field)
        current = _item(field.annotation, list) if segment.endswith("[]") else field.annotation
    assert found is not None
    return found


def _plain(value: Any) -> Any:
    """A default as YAML would write it: models as mappings, tuples as lists."""
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _fields(model: type[BaseModel], seen: set | None = None) -> set[tuple[type, str]]:
    """Every (model, field) pair reachable from ``model`` whose value holds no model."""
    seen = set() if seen is None else seen
    if model in seen:
        return set()
    seen.add(model)
    out = set()
    for name, field in model.model_fields.items():
        inner = _models_in(field.annotation)
        if not inner:
            out.add((model, name))
        for sub in inner:
            out |= _fields(sub, seen)
    return out


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _transition_table() -> dict[str, dict[str, float]]:
    [(head, rows)] = [t for t in _tables(MODEL_DOC.read_text()) if t[0][0] == "from \\ to"]
    return {
        row[0]: {col: float(v) for col, v in zip(head[1:], row[1:], strict=True)} for row in rows
    }


TRANSITION_TABLE = _transition_table()


# -- the tests ------------------------------------------------------------------------


@pytest.mark.parametrize(("path", "stated"), DEFAULT_ROWS, ids=[p for p, _ in DEFAULT_ROWS])
def test_every_stated_default_is_the_models_default(path: str, stated: str) -> None:
    model, name, field = resolve(path)
    if stated == "required":
        assert field.is_required(), f"{path} has a default, the page says it is required"
        return
    assert not field.is_required(), f"{path} is required, the page gives it a default"
    actual = field.get_default(call_default_factory=True)
    if path == "crew.transitions":
        assert actual == dict(TRANSITION_TABLE)  # stated as the table below it
        return
    literal = _code(stated)
    assert literal is not None, f"{path}: write the default as one `literal` (got {stated!r})"
    expected = yaml.safe_load(literal)
    if isinstance(actual, list) and actual and all(isinstance(m, BaseModel) for m in actual):
        # a list of models stated by their names: each must be its model's defaults
        assert [m.name for m in actual] == expected, path
        assert all(m == type(m)(name=m.name) for m in actual), path
        return
    assert _plain(actual) == expected, f"{path}: the code's default is {_plain(actual)!r}"


def test_every_scenario_field_has_a_stated_default() -> None:
    documented = {resolve(path)[:2] for path, _ in DEFAULT_ROWS}
    missing = sorted(f"{m.__name__}.{name}" for m, name in _fields(Scenario) - documented)
    # PolicySpec's fields are documented with each policy (section 6), not as defaults
    missing = [m for m in missing if not m.startswith("PolicySpec.")]
    assert not missing, f"fields without a row in docs/model.md: {missing}"


def test_the_transition_table_is_the_default() -> None:
    assert Scenario.model_fields["crew"].default_factory().transitions == TRANSITION_TABLE


POLICY_ROWS = _rows(["policy", "parameter", "default"])


@pytest.mark.parametrize(
    "row", POLICY_ROWS, ids=[f"{_code(r[0])}.{_code(r[1])}" for r in POLICY_ROWS]
)
def test_every_stated_policy_parameter_is_the_constructors_default(row: list[str]) -> None:
    policy, parameter, stated = (_code(c) for c in row[:3])
    accepted = registry.constructor_parameters(registry.get(policy))
    assert parameter in accepted, f"{policy} takes no parameter {parameter!r}"
    assert accepted[parameter] == yaml.safe_load(stated)


def test_every_builtin_policy_parameter_is_stated() -> None:
    stated = {(_code(r[0]), _code(r[1])) for r in POLICY_ROWS}
    builtin = [n for n in registry.names() if registry.get(n).__module__.startswith("policies.")]
    for name in builtin:
        for parameter, default in registry.constructor_parameters(registry.get(name)).items():
            if parameter == "prior":  # stated once for every learning policy
                assert default is None, name
                continue
            assert (name, parameter) in stated, f"{name}.{parameter} has no row in docs/model.md"


def test_the_page_names_only_files_and_names_that_exist() -> None:
    text = MODEL_DOC.read_text()
    cited = re.findall(r"`((?:mission|policies|analysis|tests)/[\w/]+\.py)(?::(\w+))?`", text)
    cited += [(f"docs/{m}", "") for m in re.findall(r"\]\(([\w-]+\.md)\)", text)]
    assert cited, "the page cites no file (has the citation style changed?)"
    for path, name in cited:
        assert (ROOT / path).is_file(), f"docs/model.md cites {path}, which does not exist"
        if name:
            assert re.search(rf"\b{name}\b", (ROOT / path).read_text()), f"{name} not in {path}"
    assert "../shared" not in text and "shared/model-spec" not in text


# -- the bounds table -----------------------------------------------------------------

_NUMBER = r"2\^63 - 1|10\^\d+|-?[\d,]+(?:\.\d+)?"
_RANGE = re.compile(rf"(>\s*)?({_NUMBER}) to ({_NUMBER})(?:$|[ ;(])")


def _number(text: str) -> float:
    if text == "2^63 - 1":
        return 2**63 - 1
    if text.startswith("10^"):
        return 10.0 ** int(text[3:])
    return float(text.replace(",", ""))


def _limits(field: FieldInfo) -> dict[str, float]:
    """The ``ge``/``gt``/``le`` constraints of a field, also inside ``Annotated | None``."""
    found: dict[str, float] = {}

    def visit(metadata: Any) -> None:
        for item in metadata:
            for key in ("ge", "gt", "le"):
                if getattr(item, key, None) is not None:
                    found[key] = getattr(item, key)
            if isinstance(item, FieldInfo):
                visit(item.metadata)

    def walk(annotation: Any) -> None:
        args = typing.get_args(annotation)
        if typing.get_origin(annotation) is typing.Annotated:
            visit(args[1:])
            walk(args[0])
        else:
            for arg in args:
                walk(arg)

    visit(field.metadata)
    walk(field.annotation)
    return found


def _bound_rows() -> list[tuple[str, bool, float, float]]:
    """(path, low is open, low, high) of every plain range of the bounds table.

    A bare name continues the previous path's block (`ground.on_duty_hours`,
    `off_duty_hours`); rows with wildcards, two ranges or prose ranges are left out.
    """
    out = []
    for row in _rows(["field", "range", "why"]):
        match = _RANGE.match(row[1])
        if "*" in row[0] or ";" in row[1] or match is None:
            continue
        block = ""
        for name in re.findall(r"`([^`]+)`", row[0]):
            path = name if "." in name or not block else f"{block}.{name}"
            block = path.rpartition(".")[0]
            out.append((path, bool(match[1]), _number(match[2]), _number(match[3])))
    return out


BOUND_ROWS = _bound_rows()


def test_the_bounds_table_covers_the_plain_ranges() -> None:
    # the parser must find the table: a test that silently checks nothing cannot fail
    assert len(BOUND_ROWS) >= 15, BOUND_ROWS


@pytest.mark.parametrize(
    ("path", "open_low", "low", "high"), BOUND_ROWS, ids=[r[0] for r in BOUND_ROWS]
)
def test_every_stated_bound_is_the_models_bound(
    path: str, open_low: bool, low: float, high: float
) -> None:
    limits = _limits(resolve(path)[2])
    assert limits.get("gt" if open_low else "ge") == low, f"{path}: the code says {limits}"
    assert limits.get("le") == high, f"{path}: the code says {limits}"
