"""Names -> selector classes.

Built-in selectors register themselves with ``@register("name")``. Third-party
packages add theirs through the entry-point group ``mission_sim.policies``::

    [project.entry-points."mission_sim.policies"]
    my_policy = "my_package.module:MySelector"

The entry-point name is the name scenarios use.
"""

from __future__ import annotations

import inspect
from importlib import metadata
from typing import Any

ENTRY_POINT_GROUP = "mission_sim.policies"

_BUILTIN: dict[str, type] = {}
_BUILTIN_MODULES = (
    "policies.baseline",
    "policies.linucb",
    "policies.klucb",
    "policies.thompson",
    "policies.greedy",
    "policies.exploit",
)
_loaded = False


class UnknownPolicyError(KeyError):
    """A scenario named a policy that no module or entry point provides."""


def register(name: str):
    """Class decorator: make a selector available under ``name``."""

    def decorator(cls: type) -> type:
        if name in _BUILTIN and _BUILTIN[name] is not cls:
            raise ValueError(f"policy name {name!r} is registered twice")
        _BUILTIN[name] = cls
        cls.registry_name = name
        return cls

    return decorator


def _load() -> dict[str, type]:
    global _loaded
    if not _loaded:
        import importlib

        for module in _BUILTIN_MODULES:
            try:
                importlib.import_module(module)
            except ModuleNotFoundError as exc:  # a family not written yet
                if exc.name != module:
                    raise
        _loaded = True
    found = dict(_BUILTIN)
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in found:
            found[ep.name] = ep.load()
    return found


def names() -> list[str]:
    """Every registered policy name, sorted."""
    return sorted(_load())


def get(name: str) -> type:
    """The selector class registered as ``name``."""
    table = _load()
    try:
        return table[name]
    except KeyError:
        raise UnknownPolicyError(name) from None


def constructor_parameters(cls: type) -> dict[str, Any]:
    """Constructor parameters of a selector class with their defaults.

    A parameter without a default maps to ``inspect.Parameter.empty``.
    """
    sig = inspect.signature(cls.__init__)
    params = {}
    for pname, p in sig.parameters.items():
        if pname == "self" or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        params[pname] = p.default
    return params


def make(name: str, params: dict[str, Any] | None = None):
    """Instantiate the selector ``name`` with keyword ``params``."""
    cls = get(name)
    return cls(**(params or {}))


def describe() -> list[tuple[str, str, dict[str, Any]]]:
    """(name, one-line summary, parameters with defaults) for every policy."""
    rows = []
    for name, cls in sorted(_load().items()):
        doc = (inspect.getdoc(cls) or "").strip().splitlines()
        rows.append((name, doc[0] if doc else "", constructor_parameters(cls)))
    return rows
