"""Names -> selector classes.

Built-in selectors register themselves with ``@register("name")``. Third-party
packages add theirs through the entry-point group ``mission_sim.policies``::

    [project.entry-points."mission_sim.policies"]
    my_policy = "my_package.module:MySelector"

The entry-point name is the name scenarios use. A module of your own that calls
``@register`` is loaded with :func:`import_plugins` (``mission-sim --import
MODULE``); the study's workers import the same modules before their first run.
Importing a plugin, like loading an entry point, runs its code: a scenario file can
name a policy but can never make mission-sim import anything.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import math
import os
import sys
import typing
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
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
    "policies.softmax",
    "policies.conservative",
    "policies.drift_aware",
)
_loaded = False


class UnknownPolicyError(KeyError):
    """A scenario named a policy that no module or entry point provides."""


class PluginError(ValueError):
    """A plugin module or an entry point of ``mission_sim.policies`` could not be loaded."""


#: the plugin modules (names or ``.py`` paths) this process imported, in order: a
#: study hands them to its workers (``mission.study.plan.WorkItem.plugins``)
_PLUGINS: list[str] = []


def import_plugins(modules: Iterable[str]) -> None:
    """Import each plugin module (a dotted name or a ``.py`` file path), once a process.

    A name is looked up on ``sys.path`` and then in the current folder, as
    ``python -m`` would; a path to a ``.py`` file is loaded under its stem. Raises
    ``PluginError`` naming the module and why when it cannot be imported.
    """
    for module in modules:
        # a file by its absolute path: a worker in another folder finds the same file
        key = str(Path(module).resolve()) if module.endswith(".py") else module
        if key in _PLUGINS:
            continue
        try:
            if module.endswith(".py"):
                _import_file(Path(module))
            else:
                key = _import_name(module)
        except PluginError:
            raise
        except Exception as exc:  # noqa: BLE001 - any failure of a plugin's own code
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise PluginError(
                f"--import {module}: importing it failed: {type(exc).__name__}"
                f"{': ' + first if first else ''}"
            ) from exc
        if key not in _PLUGINS:
            _PLUGINS.append(key)


def _import_name(module: str) -> str:
    if importlib.util.find_spec(module.split(".")[0]) is None and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # last: never shadows an installed module
    if importlib.util.find_spec(module.split(".")[0]) is None:
        raise PluginError(
            f"--import {module}: no such module (expected an installed module, one in "
            f"the current folder, or a path to a .py file)"
        )
    imported = importlib.import_module(module)
    origin = getattr(imported, "__file__", None) or ""
    if os.path.dirname(origin) == os.getcwd() and not origin.endswith("__init__.py"):
        return origin  # found in this folder: a worker elsewhere finds it by its path
    return module


def _import_file(path: Path) -> None:
    if not path.is_file():
        raise PluginError(f"--import {path}: no such file (expected a path to a .py file)")
    name = path.stem
    spec = importlib.util.spec_from_file_location(name, path.resolve())
    if spec is None or spec.loader is None or not name.isidentifier():
        raise PluginError(f"--import {path}: cannot be imported (its stem must be a name)")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # pickling a policy of this module finds it again
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise


def plugin_modules() -> tuple[str, ...]:
    """The plugin modules this process imported (``import_plugins``), in order."""
    return tuple(_PLUGINS)


def register(name: str):
    """Class decorator: make a selector available under ``name``.

    The same class registered again under the same name is a no-op, even as another
    class object: a module that is both an entry point and ``--import``-ed (or imported
    under two names) runs twice, and its two copies of one class are one policy
    (:func:`same_policy`). Another class under a taken name is an error.
    """

    def decorator(cls: type) -> type:
        taken = _BUILTIN.get(name)
        if taken is not None and not same_policy(taken, cls):
            raise ValueError(
                f"policy name {name!r} is registered twice: by {_where(taken)} and by "
                f"{_where(cls)} (rename one of them)"
            )
        if taken is None:
            _BUILTIN[name] = cls
        cls.registry_name = name
        return cls

    return decorator


def same_policy(a: type, b: type) -> bool:
    """Whether ``a`` and ``b`` are one policy: the same class object, or two copies of
    one class (the same qualified name defined in the same source file), as a module
    loaded twice gives."""
    if a is b:
        return True
    if a.__qualname__ != b.__qualname__:
        return False
    source_a, source_b = _source_file(a), _source_file(b)
    return source_a is not None and source_a == source_b


def _source_file(cls: type) -> Path | None:
    module = sys.modules.get(cls.__module__)
    file = getattr(module, "__file__", None)
    return Path(file).resolve() if file else None


def _where(cls: type) -> str:
    source = _source_file(cls)
    return f"{cls.__module__}.{cls.__qualname__}" + (f" ({source})" if source else "")


def _load() -> dict[str, type]:
    global _loaded
    if not _loaded:
        for module in _BUILTIN_MODULES:
            importlib.import_module(module)
        _loaded = True
    found = dict(_BUILTIN)
    for name, cls in _entry_point_classes().items():
        if name in found and not same_policy(found[name], cls):
            # silently keeping either one would run another policy than the user meant
            raise PluginError(
                f"entry point {name!r} of group {ENTRY_POINT_GROUP} "
                f"({cls.__module__}.{cls.__qualname__}) has the name of another policy "
                f"({found[name].__module__}.{found[name].__qualname__}); rename the entry "
                "point in its package's pyproject.toml"
            )
        found.setdefault(name, cls)
    return found


_ENTRY_POINTS: dict[str, type] | None = None


def _entry_point_classes() -> dict[str, type]:
    # Scanning the installed distributions' metadata costs ~8 ms, and validation
    # asks for policies a few times per policy per sweep cell: scan once a process.
    global _ENTRY_POINTS
    if _ENTRY_POINTS is None:
        found = {}
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            try:
                found[ep.name] = ep.load()
            except Exception as exc:  # noqa: BLE001 - a broken third-party package
                dist = getattr(ep.dist, "name", None) or "an installed package"
                raise PluginError(
                    f"entry point {ep.name!r} = {ep.value!r} of group {ENTRY_POINT_GROUP} "
                    f"(from {dist}) failed to load: {type(exc).__name__}: {exc} "
                    f"(fix or uninstall {dist})"
                ) from exc
        _ENTRY_POINTS = found
    return _ENTRY_POINTS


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


@dataclass(frozen=True, slots=True)
class Bound:
    """The range of a number parameter: ``lo < x`` (or ``<=``) and ``x <= hi``."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False

    def ok(self, x: float) -> bool:
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return False
        return self.hi is None or x <= self.hi

    def __str__(self) -> str:
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {_number(self.lo)}")
        if self.hi is not None:
            parts.append(f"<= {_number(self.hi)}")
        return " and ".join(parts)


def _number(x: float) -> str:
    """A bound as a reader writes it: 1000000 rather than 1e+06."""
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e16 else f"{x:g}"


#: The built-in policies' parameter bounds, declared once: the types and defaults
#: come from each constructor's signature. A third-party selector may declare its
#: own as a class attribute ``parameter_bounds = {"name": Bound(...)}``; without
#: one its parameters are checked against their annotated types only.
BUILTIN_BOUNDS: dict[str, dict[str, Bound]] = {
    "linucb_disjoint": {
        "alpha": Bound(0.0, 1e3, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
    },
    "linucb_hybrid": {
        "alpha": Bound(0.0, 1e3, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
    },
    "linucb_discounted": {
        "gamma": Bound(0.0, 1.0, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
        "alpha": Bound(0.0, 1e3, lo_open=True),
    },
    "lints": {"v": Bound(0.0, 1e3, lo_open=True), "lambda_": Bound(0.0, 1e6, lo_open=True)},
    "epsilon_greedy": {"epsilon": Bound(0.0, 1.0), "lambda_": Bound(0.0, 1e6, lo_open=True)},
    "proficiency_ucb": {"alpha": Bound(0.0, 1e3), "lambda_": Bound(0.0, 1e6, lo_open=True)},
    "softmax": {
        "temperature": Bound(0.0, 1e3, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
    },
    "softmax_table": {"temperature": Bound(0.0, 1e3, lo_open=True)},
    "klempucb": {
        "c": Bound(0.0, 1e3, lo_open=True),
        "reward_max": Bound(0.0, 1e6, lo_open=True),
        # the state holds bins + 1 counts per (subtask, actor)
        "bins": Bound(1, 10_000),
    },
    "conservative_linucb": {
        "alpha": Bound(0.0, 1.0),
        "beta": Bound(0.0, 1e3, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
    },
    # a window's rows are held per subtask type: 10,000 x features floats each
    "sliding_linucb": {
        "window": Bound(1, 10_000),
        "alpha": Bound(0.0, 1e3, lo_open=True),
        "lambda_": Bound(0.0, 1e6, lo_open=True),
    },
    "m_ucb": {
        "window": Bound(2, 10_000),
        "threshold": Bound(0.0, 1e6, lo_open=True),
        "gamma": Bound(0.0, 1.0),
        "reward_max": Bound(0.0, 1e6, lo_open=True),
    },
}


#: The built-in policies whose every choice is deterministic (an argmax with a fixed
#: tie rule): each logs probability exactly 1. A third-party selector may say so with
#: a class attribute ``deterministic = True``; ``evaluate`` then refuses a ledger in
#: which its rows hold any other probability.
BUILTIN_DETERMINISTIC = frozenset(
    {
        "informed_static",
        "uninformed_static",
        "linucb_disjoint",
        "linucb_hybrid",
        "linucb_discounted",
        "klempucb",
        "proficiency_ucb",
    }
)


def is_deterministic(cls: type) -> bool:
    """Whether every choice of a ``cls`` selector has probability 1."""
    declared = getattr(cls, "deterministic", None)
    if declared is not None:
        return bool(declared)
    return getattr(cls, "registry_name", "") in BUILTIN_DETERMINISTIC


@dataclass(frozen=True, slots=True)
class Parameter:
    """One declared constructor parameter of a selector."""

    name: str
    kind: str  # "number", "whole number", "true or false", "ledger path(s)", or "any"
    default: Any
    bound: Bound | None = None

    @property
    def expected(self) -> str:
        if self.kind == "whole number" and self.bound is not None:
            return f"a whole number {self.bound}"
        if self.kind == "number" and self.bound is not None:
            return f"a number {self.bound}"
        if self.kind == "ledger path(s)":
            return "a ledger file path or a list of them"
        return {"number": "a number", "whole number": "a whole number"}.get(self.kind, self.kind)

    def problem(self, value: Any) -> str | None:
        """Why ``value`` is not acceptable, or None."""
        if self.kind == "any":
            return None
        if self.kind == "true or false":
            ok = isinstance(value, bool)
        elif self.kind == "ledger path(s)":
            ok = value is None or isinstance(value, str | os.PathLike)
            if isinstance(value, list):
                ok = all(isinstance(v, str | os.PathLike) for v in value)
        else:
            whole = self.kind == "whole number"
            ok = (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and (isinstance(value, int) or (not whole and math.isfinite(value)))
                and (self.bound is None or self.bound.ok(value))
            )
        if ok:
            return None
        hint = number_hint(value, self.kind == "whole number") if self.kind in _NUMBERS else ""
        return f"got {value!r} (expected {self.expected}{hint})"


_NUMBERS = ("number", "whole number")


def number_hint(value: Any, whole: bool) -> str:
    """How to write ``value`` as the number a number field takes, or "" if no hint helps.

    The one rule for every number, scenario fields (mission.config) and policy
    parameters alike: a
    quoted number is text (``"7"``: write 7 without quotes), and a whole-number
    field takes digits only (``6.0`` or ``7e0``: write 6, 7).
    """
    if isinstance(value, str):
        text = value.strip()
        try:
            number = float(text)
        except ValueError:
            return ""
        if math.isfinite(number):
            return f"; write {text} without quotes: a quoted value is text"
        return ""
    if whole and isinstance(value, float) and math.isfinite(value) and value.is_integer():
        return f"; write {int(value)}: a whole number is written without a decimal point"
    return ""


def _kind(annotation: Any, default: Any) -> str:
    if annotation is inspect.Parameter.empty or annotation is Any:
        annotation = type(default) if default not in (None, inspect.Parameter.empty) else None
    if annotation is bool:
        return "true or false"
    if annotation is int:
        return "whole number"
    if annotation is float:
        return "number"
    args = set(typing.get_args(annotation))
    if (
        str in args
        and type(None) in args
        and any(typing.get_origin(a) in (Sequence, list) for a in args)
    ):
        return "ledger path(s)"
    return "any"


def declared_parameters(cls: type) -> dict[str, Parameter]:
    """Each constructor parameter of ``cls`` with its kind, default and bound.

    Kinds come from the constructor's annotations (or a default's type), bounds from
    ``cls.parameter_bounds`` or, for the built-ins, ``BUILTIN_BOUNDS``.
    """
    try:
        hints = typing.get_type_hints(cls.__init__)
    except Exception:  # noqa: BLE001 - an annotation a third party cannot resolve here
        hints = {}
    bounds = getattr(cls, "parameter_bounds", None)
    if bounds is None:
        bounds = BUILTIN_BOUNDS.get(getattr(cls, "registry_name", ""), {})
    out = {}
    for pname, default in constructor_parameters(cls).items():
        kind = _kind(hints.get(pname, inspect.Parameter.empty), default)
        bound = bounds.get(pname)
        if bound is not None and kind == "any":
            kind = "number"
        out[pname] = Parameter(pname, kind, default, bound)
    return out


def check_parameters(cls: type, params: dict[str, Any]) -> list[tuple[tuple, str]]:
    """``(key,), message`` for each given parameter of a wrong type or out of range."""
    declared = declared_parameters(cls)
    issues = []
    for key, value in params.items():
        param = declared.get(key)
        why = param.problem(value) if param is not None else None
        if why is not None:
            issues.append(((key,), why))
    return issues


def make(name: str, params: dict[str, Any] | None = None):
    """Instantiate the selector ``name`` with keyword ``params``."""
    cls = get(name)
    return cls(**(params or {}))


def describe() -> list[tuple[str, str, dict[str, Parameter]]]:
    """(name, one-line summary, declared parameters) for every policy."""
    rows = []
    for name, cls in sorted(_load().items()):
        doc = (inspect.getdoc(cls) or "").strip().splitlines()
        rows.append((name, doc[0] if doc else "", declared_parameters(cls)))
    return rows
