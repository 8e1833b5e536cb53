"""Dotted field paths (``clock.duration_days``, ``actors.crew[1]``): how a location
is written in a message, how an override or a sweep sets one in a mapping, and
which model owns the field a path ends at.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel


def dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


# --------------------------------------------------------------------------------------
# dotted paths (overrides and sweeps)


def set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in nested mappings, creating intermediate mappings."""
    parts = dotted.split(".")
    node = data
    for part in parts[:-1]:
        nxt = node.get(part)
        if not isinstance(nxt, dict):
            nxt = {} if nxt is None else nxt
            if not isinstance(nxt, dict):
                raise KeyError(dotted)
            node[part] = nxt
        node = nxt
    node[parts[-1]] = value


def model_at(root: type[BaseModel], loc: tuple) -> type[BaseModel] | None:
    """The model class below ``root`` that owns the field at ``loc`` (for did-you-mean hints)."""
    model: Any = root
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        model = first_model(ann)
        if model is None:
            return None
    return model


def first_model(ann: Any) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = first_model(arg)
        if found is not None:
            return found
    return None
