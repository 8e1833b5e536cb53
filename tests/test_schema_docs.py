"""The JSON Schema explains every field and knows every policy's parameters, and
docs/scenarios.md is generated from it (this test fails when the page is stale)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

import policies
from mission.config import json_schema
from mission.config.docs import PAGE, render
from policies import BaseSelector, Decision
from policies.registry import Bound

jsonschema = pytest.importorskip("jsonschema")
REPO = Path(__file__).resolve().parent.parent


def all_properties(schema: dict) -> dict[str, dict]:
    out = {f"Scenario.{k}": v for k, v in schema["properties"].items()}
    for name, model in schema["$defs"].items():
        out.update({f"{name}.{k}": v for k, v in model.get("properties", {}).items()})
    return out


def test_every_field_has_a_one_line_description() -> None:
    props = all_properties(json_schema())
    assert len(props) > 140  # the scenario's ~108 fields and every policy's parameters
    missing = [k for k, v in props.items() if not v.get("description")]
    assert missing == []
    assert all("\n" not in v["description"] for v in props.values())
    # units where a number has one, inside the text: "unit" is no JSON Schema keyword
    assert props["Clock.tick_minutes"]["description"].endswith("[minutes]")
    assert props["Ground.on_duty_hours"]["description"].endswith("[hours]")
    assert [k for k, v in props.items() if "unit" in v] == []


def test_bounds_are_json_schema_keywords() -> None:
    clock = json_schema()["$defs"]["Clock"]["properties"]["tick_minutes"]
    assert (clock["minimum"], clock["maximum"]) == (0.1, 1440.0)
    assert "ge" not in clock and "le" not in clock


@pytest.mark.parametrize("path", sorted((REPO / "scenarios").glob("*.yaml")), ids=lambda p: p.name)
@pytest.mark.slow
def test_every_shipped_scenario_satisfies_the_schema(path: Path) -> None:
    jsonschema.validate(yaml.safe_load(path.read_text()), json_schema())


def scenario_with(policy: object) -> dict:
    return {"name": "x", "actors": {"crew": 1, "ground": 1}, "policies": [policy]}


@pytest.mark.parametrize(
    "policy",
    [
        {"name": "linucb_disjoint", "alhpa": 1.0},  # misspelt parameter
        {"name": "linucb_disjoint", "alpha": 0},  # out of its bound (> 0)
        {"name": "klempucb", "bins": 2.5},  # a whole number
        {"name": "no_such_policy"},
        "no_such_policy",
    ],
)
def test_an_editor_catches_a_bad_policy(policy) -> None:
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(scenario_with(policy), json_schema())


@pytest.mark.slow
def test_a_registered_third_party_policy_has_its_own_schema() -> None:
    @policies.register("test_schema_policy")
    class Mine(BaseSelector):
        """A policy of one's own."""

        parameter_bounds = {"width": Bound(0, 10)}

        def __init__(self, width: float = 2.0, greedy: bool = True):
            self.width, self.greedy = width, greedy

        def select(self, request):
            return Decision(0)

    schema = json_schema()
    mine = schema["$defs"]["Policy_test_schema_policy"]
    assert mine["description"] == "A policy of one's own."
    assert mine["properties"]["width"] == {
        "type": "number", "minimum": 0, "maximum": 10, "default": 2.0, "description": "width",
    }  # fmt: skip
    assert mine["properties"]["greedy"]["type"] == "boolean"
    jsonschema.validate(scenario_with({"name": "test_schema_policy", "width": 3}), schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(scenario_with({"name": "test_schema_policy", "width": 11}), schema)


def test_docs_scenarios_md_is_generated_from_the_schema() -> None:
    assert PAGE.read_text() == render(), (
        "docs/scenarios.md is stale: run python -m mission.config.docs"
    )


def test_docs_scenarios_md_has_every_field_and_built_in_policy() -> None:
    text = PAGE.read_text()
    schema = json_schema()
    for key in all_properties(schema):
        model, field = key.split(".")
        policy = model.removeprefix("Policy_")
        if model.startswith("Policy_") and (
            field in ("name", "label") or f"### `{policy}`" not in text
        ):
            continue  # the page lists the built-ins only, not what is installed
        assert f"| `{field}` |" in text, key
    for name in ("linucb_hybrid", "klempucb", "lints"):
        assert f"### `{name}`" in text
