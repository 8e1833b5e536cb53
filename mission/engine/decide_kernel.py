"""The decision kernel's per-request work compiled with Numba, bit for bit the numpy code.

Why compiled: :meth:`mission.engine.kernel.DecisionKernel.decide` is some twenty numpy
calls on ``(R, A)`` arrays of a few hundred numbers per request (4 actors, ~125
lanes), so the calls, not the arithmetic, are its cost: ~33 us a request, 2071
requests a run of mars_sol, once per policy and once for the oracle's pass. Here
the work before the policy's choice (:func:`prepare`) and after it (:func:`record`)
is one call each, and the oracle's pass over a whole tape (:func:`oracle_pass`) is
one call with no Python per request at all.

Why the bits are the same: each number is the same IEEE operation as in the numpy
code, on the same operands: a reward is ``(base * proficiency) / cost``, the observed
one ``reward + noise``, a proficiency ``min(proficiency + step, cap)``. The argmax is
numpy's: the first maximum, or the first NaN if there is one, with ``-inf`` for an
actor not available (``np.where(available, rewards, -inf)``); the cap is
``np.minimum``'s: NaN if either is NaN, else the cap unless the grown value is below
it. ``tests/test_decide_kernel.py`` holds the kernel to the numpy code's bits.

Numba is optional, as for :mod:`policies.klucb_kernel`: this module fails to import
without it, and the kernel then runs its numpy code, with the same results.

Layout: the records are two event-major arrays, ``ints`` ``(3, capacity, R)`` and
``floats`` ``(5, capacity, R)``, one row per kind of record (the indices below);
proficiency is stored ``(R, subtasks, actors)``.
"""

from __future__ import annotations

import numba  # noqa: F401 - the module fails to import, as documented, without Numba
import numpy as np

from policies import compiled

#: rows of ``ints``
SUBTASK, ACTOR, ORACLE_ACTOR = 0, 1, 2
#: rows of ``floats``
PROBABILITY, PROFICIENCY, REWARD, OBSERVED, ORACLE_REWARD = 0, 1, 2, 3, 4

#: error_model="numpy": a zero cost gives inf or nan as in numpy, instead of raising
jit = compiled.jit(error_model="numpy")


@jit
def prepare(proficiency, subtasks, base, cost, available, masked, prof, rewards, ints, floats, n):
    """One request in every lane, before the choice: each actor's proficiency into
    ``prof`` and reward into ``rewards`` ``(R, A)``; the oracle's best actor and its
    reward into record row ``n``.

    ``subtasks`` ``(R,)``; ``base``, ``cost`` ``(R, A)``; ``available`` ``(R, A)``, read
    only where ``masked``. Returns -1, or the first lane whose subtask is not one of
    the table's (nothing is read or written for it: no write out of the table).
    """
    R, A = prof.shape
    for r in range(R):
        j = subtasks[r]
        if j < 0 or j >= proficiency.shape[1]:
            return r
        for a in range(A):
            p = proficiency[r, j, a]
            prof[r, a] = p
            rewards[r, a] = base[r, a] * p / cost[r, a]
        best = 0
        top = rewards[r, 0] if not masked or available[r, 0] else -np.inf
        if top == top:  # numpy's argmax: the first maximum, or the first NaN
            for a in range(1, A):
                v = rewards[r, a] if not masked or available[r, a] else -np.inf
                if not v <= top:
                    best, top = a, v
                    if v != v:
                        break
        ints[ORACLE_ACTOR, n, r] = best
        floats[ORACLE_REWARD, n, r] = rewards[r, best]
    return -1


@jit
def record(
    actors, probabilities, check, available, masked, subtasks, noise, noisy, prof, rewards,
    proficiency, step, cap, capped, ints, floats, n,
):  # fmt: skip
    """One request in every lane, after the choice ``actors`` (with ``probabilities``)
    ``(R,)``: its records into row ``n``, the chosen actor's proficiency grown.

    With ``check``, nothing is written if a lane's answer breaks the protocol (the
    conditions of ``policies.lanes.lane_fault``); that first lane is returned, else -1.
    ``noise`` ``(R, A)`` is read only where ``noisy``, ``cap`` only where ``capped``.
    """
    R, A = prof.shape
    if check:
        for r in range(R):
            a, p = actors[r], probabilities[r]
            if a < 0 or a >= A or not (p > 0.0 and p <= 1.0) or (masked and not available[r, a]):
                return r
    for r in range(R):
        a, j = actors[r], subtasks[r]
        reward = rewards[r, a]
        floats[REWARD, n, r] = reward
        floats[OBSERVED, n, r] = reward + noise[r, a] if noisy else reward
        p = prof[r, a]
        floats[PROFICIENCY, n, r] = p
        floats[PROBABILITY, n, r] = probabilities[r]
        ints[SUBTASK, n, r] = j
        ints[ACTOR, n, r] = a
        grown = p + step
        if capped and grown == grown and not grown < cap:
            grown = cap
        proficiency[r, j, a] = grown
    return -1


@jit
def oracle_pass(
    proficiency, types, base, cost, noise, noisy, step, cap, capped, prof, rewards, ones,
    ints, floats, n,
):  # fmt: skip
    """Every request of request-major tapes (``types`` ``(E, R)``, ``base``, ``cost``,
    ``noise`` ``(E, R, A)``) decided by the oracle (its best actor, probability 1),
    into record rows ``n`` to ``n + E - 1``. Returns -1, or the first request with a
    subtask not in the table (``prepare``), where the pass stopped."""
    no_mask = np.ones((1, 1), dtype=np.bool_)
    for e in range(base.shape[0]):
        if prepare(
            proficiency, types[e], base[e], cost[e], no_mask, False, prof, rewards, ints,
            floats, n + e,
        ) >= 0:  # fmt: skip
            return e
        record(
            ints[ORACLE_ACTOR, n + e], ones, False, no_mask, False, types[e],
            noise[e if noisy else 0], noisy, prof, rewards, proficiency, step, cap, capped,
            ints, floats, n + e,
        )  # fmt: skip
    return -1


def warm_up() -> None:
    """Load (or compile) the kernels now, with the argument types the engine uses."""
    compiled.warm_up((prepare, record, oracle_pass), _tiny_calls)


def _tiny_calls() -> None:
    R, E, A, J = 1, 1, 2, 1
    proficiency = np.ones((R, J, A))
    types = np.zeros((E, R), dtype=np.int64)
    base, cost, noise = np.ones((E, R, A)), np.ones((E, R, A)), np.zeros((E, R, A))
    mask = np.ones((R, A), dtype=np.bool_)
    prof, rewards = np.empty((R, A)), np.empty((R, A))
    ints, floats = np.zeros((3, E, R), dtype=np.int64), np.zeros((5, E, R))
    actors, ones = np.zeros(R, dtype=np.int64), np.ones(R)
    prepare(proficiency, types[0], base[0], cost[0], mask, True, prof, rewards, ints, floats, 0)
    # actors in a strided view too, as some lanes answer (a column of their table)
    for chosen in (actors, np.zeros((2, 2), dtype=np.int64)[:, 0]):
        record(chosen, ones, True, mask, True, types[0], noise[0], True, prof, rewards,
               proficiency, 0.1, 1.0, True, ints, floats, 0)  # fmt: skip
    oracle_pass(proficiency, types, base, cost, noise, True, 0.1, 1.0, True, prof, rewards,
                ones, ints, floats, 0)  # fmt: skip
