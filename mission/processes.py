"""World processes of your own: SimPy processes a scenario switches on by name.

A world process is a generator function decorated with :func:`world_process`, in a
module given to ``mission-sim --import FILE`` (or installed and imported by one):

.. code-block:: python

    from mission.processes import world_process

    @world_process("dust_storm")
    def dust_storm(world, rng, *, every_hours: float = 72.0, lasts_hours: float = 12.0):
        while True:
            yield world.after_hours(rng.exponential(every_hours))
            ...

and a scenario lists it, with its parameters, under ``world_processes:``::

    world_processes:
      - name: dust_storm
        every_hours: 48

Each run starts every listed process on the run's calendar (``world.env``) after the
clock and the humans, in the scenario's order, with its own random stream (keyed by
its label, so adding a process moves no other draw). It runs in both modes. What it
may touch is the world, never a decision: move a human (``Human.move_to``), bar
locations (``Human.bar`` / ``allow``), make an actor unavailable or dearer to ask
(``Human.set_condition``). In study mode the world is simulated before the policies
decide, and every policy of a run faces the same world (common random numbers);
in task mode each policy has its own world, built from the same streams. Use
``world.after_hours`` (or ``world.timeout`` in ticks) rather than ``env.timeout``:
those events are processed before a robot's failure at the same instant, as every
world event is, so the request sees the change.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Generator
from typing import Any

#: a world process: ``process(world, rng, **params)`` returning a SimPy generator
WorldProcess = Callable[..., Generator]

_REGISTRY: dict[str, WorldProcess] = {}


class UnknownProcessError(KeyError):
    """A scenario names a world process nobody registered."""


def world_process(name: str) -> Callable[[WorldProcess], WorldProcess]:
    """Register the decorated generator function as the world process ``name``."""

    def decorator(function: WorldProcess) -> WorldProcess:
        if not inspect.isgeneratorfunction(function):
            raise TypeError(
                f"world process {name!r}: {function.__qualname__} must be a generator "
                "function (a SimPy process: it yields events)"
            )
        known = _REGISTRY.get(name)
        if known is not None and known.__qualname__ != function.__qualname__:
            raise ValueError(f"world process {name!r} is registered twice")
        _REGISTRY[name] = function
        return function

    return decorator


def names() -> list[str]:
    """The registered world processes, sorted."""
    return sorted(_REGISTRY)


def get(name: str) -> WorldProcess:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownProcessError(name) from None


def parameter_problems(name: str, params: dict[str, Any]) -> list[tuple[tuple, str]]:
    """What is wrong with ``params`` for process ``name``: ``[(field path, message)]``.

    The parameters are the function's keyword arguments after ``(world, rng)``; a
    default makes one optional. Types are checked by the function itself, at the start
    of a run (a failed run names them).
    """
    signature = inspect.signature(get(name))
    accepted = [
        p
        for p in list(signature.parameters.values())[2:]
        if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)
    ]
    known = {p.name for p in accepted}
    problems: list[tuple[tuple, str]] = [
        ((key,), f"unknown parameter (expected one of: {', '.join(sorted(known)) or 'none'})")
        for key in params
        if key not in known
    ]
    problems += [
        ((p.name,), "missing (this world process has no default for it)")
        for p in accepted
        if p.default is p.empty and p.name not in params
    ]
    return problems
