"""The JSON Schema of scenario files, for editors (``mission-sim schema``)."""

from __future__ import annotations

from typing import Any

from mission.config.scenario import Scenario


def json_schema() -> dict[str, Any]:
    """The JSON Schema of scenario files, for editors.

    The models' schema plus the shorthands the validators accept: ``actors`` as
    ``{crew: N | [names], ground: ...}``, ``subtasks`` as a count or a list of
    names, ``policies`` as a list of names.
    """
    schema = Scenario.model_json_schema()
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
        "anyOf": [
            props["actors"],
            {
                "type": "object",
                "properties": {"crew": group, "ground": group},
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
    props["policies"] = {
        **{k: v for k, v in props["policies"].items() if k != "type" and k != "items"},
        "type": "array",
        "items": {"anyOf": [{"type": "string"}, props["policies"].get("items", {})]},
    }
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema
