"""The JSON Schema of scenario files, for editors (``mission-sim schema``).

Every field carries the one-line description and unit declared with it
(``described`` in ``base.py``), and each registered policy, third-party ones included, has its own parameter schema: the
items of ``policies`` are a union discriminated on ``name``, built from the registry
when the schema is asked for, so a misspelt parameter is caught by an editor too.
"""

from __future__ import annotations

import inspect
import re
from typing import Any

from mission.config.policy_specs import PolicySpec
from mission.config.scenario import Scenario


def json_schema(policy_names: list[str] | None = None) -> dict[str, Any]:
    """The JSON Schema of scenario files, for editors.

    The models' schema plus the shorthands the validators accept: ``actors`` as
    ``{crew: N | [names], ground: ...}``, ``subtasks`` as a count or a list of
    names, ``policies`` as a list of names or of ``{name: ..., parameters}`` objects,
    one schema per registered policy (``policy_names``: only those), and a sweep's
    ranges as ``[low, high]``.
    """
    schema = Scenario.model_json_schema()
    _describe(schema)
    for model in schema.get("$defs", {}).values():
        _describe(model)
    props = schema["properties"]
    group = {
        "anyOf": [
            {"type": "integer", "minimum": 0},
            {
                "type": "array",
                "items": {"anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}]},
            },
        ]
    }
    props["actors"] = {
        "title": "Actors",
        "description": props["actors"].get("description", ""),
        "anyOf": [
            {k: v for k, v in props["actors"].items() if k != "description"},
            {
                "type": "object",
                "properties": {
                    "crew": {**group, "description": "crew: a count or a list of names"},
                    "ground": {**group, "description": "ground controllers: a count or names"},
                },
                "additionalProperties": False,
            },
        ],
    }
    props["subtasks"] = {
        **{k: v for k, v in props["subtasks"].items() if k != "type" and k != "items"},
        "anyOf": [
            {"type": "integer", "minimum": 1},
            {
                "type": "array",
                "items": {"anyOf": [{"type": "string"}, props["subtasks"].get("items", {})]},
            },
        ],
    }
    schema["$defs"].update(policy_schemas(policy_names))
    names = policy_names if policy_names is not None else _registered()
    props["policies"] = {
        **{k: v for k, v in props["policies"].items() if k != "type" and k != "items"},
        "type": "array",
        "items": {
            "anyOf": [
                {"type": "string", "enum": names, "description": "a policy by name, defaults"},
                {
                    "oneOf": [{"$ref": f"#/$defs/{_def_name(n)}"} for n in names],
                    "discriminator": {
                        "propertyName": "name",
                        "mapping": {n: f"#/$defs/{_def_name(n)}" for n in names},
                    },
                },
            ]
        },
    }
    # a sampled range is also written [low, high] (SweepRange's short form)
    for option in schema["$defs"]["Sweep"]["properties"]["ranges"].get("anyOf", []):
        if "additionalProperties" in option:
            option["additionalProperties"] = {
                "anyOf": [
                    option["additionalProperties"],
                    {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
                ]
            }
    schema["$defs"].pop("PolicySpec", None)
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


#: pydantic writes the bounds of ``Annotated[float, BeforeValidator, Field(ge=...)]`` under
#: their Python names, which JSON Schema (and so every editor) ignores
_BOUND_KEYS = {"ge": "minimum", "gt": "exclusiveMinimum", "le": "maximum", "lt": "exclusiveMaximum"}


def _json_bounds(node: Any) -> None:
    if isinstance(node, dict):
        if "type" in node and node.get("type") in ("number", "integer"):
            for key, json_key in _BOUND_KEYS.items():
                if key in node:
                    node[json_key] = node.pop(key)
        for value in node.values():
            _json_bounds(value)
    elif isinstance(node, list):
        for value in node:
            _json_bounds(value)


def _describe(model: dict[str, Any]) -> None:
    _json_bounds(model.get("properties", {}))
    for prop in model.get("properties", {}).values():
        # "unit" is no JSON Schema keyword: an editor shows it only inside the text
        unit, text = prop.pop("unit", None), prop.pop("description", None)
        if text:
            prop["description"] = f"{text} [{unit}]" if unit else text


def field_units() -> dict[str, dict[str, str]]:
    """The unit of each number field that has one, by model (the schema's ``$defs``
    name, ``Scenario`` for the top level) and field, as declared with ``described``."""
    schema = Scenario.model_json_schema()
    models = {"Scenario": schema, **schema.get("$defs", {})}
    return {
        name: {f: p["unit"] for f, p in model.get("properties", {}).items() if "unit" in p}
        for name, model in models.items()
    }


def _registered() -> list[str]:
    from policies import registry

    return registry.names()


def _def_name(policy: str) -> str:
    return "Policy_" + policy


_JSON_KIND = {
    "number": {"type": "number"},
    "whole number": {"type": "integer"},
    "true or false": {"type": "boolean"},
    "ledger path(s)": {
        "anyOf": [
            {"type": "null"},
            {"type": "string", "minLength": 1},
            {"type": "array", "items": {"type": "string", "minLength": 1}},
        ]
    },
    "any": {},
}


def parameter_docs(cls: type) -> dict[str, str]:
    """``name: text`` lines of a policy class's docstring ``Parameters:`` section."""
    doc = inspect.getdoc(cls) or ""
    section = doc.partition("Parameters:")[2]
    found: dict[str, str] = {}
    current = None
    for line in section.splitlines():
        match = re.match(r"\s{0,8}(\w+): (.*)", line)
        if match:
            current = match.group(1)
            found[current] = match.group(2).strip()
        elif current and line.strip() and line.startswith("    "):
            found[current] += " " + line.strip()
        elif not line.strip() and found:
            break
    return found


def policy_schemas(policy_names: list[str] | None = None) -> dict[str, Any]:
    """One object schema per registered policy: ``name``, ``label`` and its parameters."""
    from policies import registry

    out = {}
    for name in policy_names if policy_names is not None else registry.names():
        cls = registry.get(name)
        docs = parameter_docs(cls)
        summary = ((inspect.getdoc(cls) or "").strip().splitlines() or [""])[0]
        props: dict[str, Any] = {
            "name": {"const": name, "description": PolicySpec.model_fields["name"].description},
            "label": {
                "anyOf": [
                    {"type": "string", "pattern": "^[A-Za-z_][A-Za-z0-9_.-]{0,63}$"},
                    {"type": "null"},
                ],
                "description": PolicySpec.model_fields["label"].description,
            },
        }
        required = ["name"]
        for pname, param in registry.declared_parameters(cls).items():
            prop: dict[str, Any] = dict(_JSON_KIND[param.kind])
            if param.bound is not None:
                b = param.bound
                if b.lo is not None:
                    prop["exclusiveMinimum" if b.lo_open else "minimum"] = b.lo
                if b.hi is not None:
                    prop["maximum"] = b.hi
            if param.default is inspect.Parameter.empty:
                required.append(pname)
            else:
                prop["default"] = param.default
            text = docs.get(pname, "")
            prop["description"] = re.sub(r",? ?default [^,;]*\.?$", "", text) or pname
            props[pname] = prop
        out[_def_name(name)] = {
            "title": name,
            "description": summary,
            "type": "object",
            "properties": props,
            "required": required,
            "additionalProperties": False,
        }
    return out
