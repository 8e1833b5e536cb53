"""The decision kernel's compiled path (mission/engine/decide_kernel.py) gives the numpy
code's bits: every record, every proficiency, everything the policy is shown, on random
blocks with ties, NaN and infinite rewards, noise, masks and a cap; it refuses a
policy's bad answers with the same words; and where Numba is missing or broken, the
numpy code runs the same ledger."""

from __future__ import annotations

import hashlib
import importlib.util

import numpy as np
import pytest
from conftest import hide_numba, small_scenario

import mission.engine.kernel as kernel_module
from mission.engine.kernel import DecisionKernel, RequestColumns
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from policies.base import PolicyError

pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="Numba is not installed"),
    # the blocks' zero costs: the numpy code's division says so, the kernel's does not
    pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning"),
    pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning"),
]

R, E, J = 7, 80, 3
ACTOR_FEATURES = ["time_awake", "stress"]


class Chooser:
    """Native lanes (their answers checked by the kernel) that choose at random among
    the free actors, or answer ``bad`` at event ``bad_at``; they keep what they saw."""

    def __init__(self, n_actors: int, seed: int, bad=None, bad_at: int = -1):
        self.rng = np.random.default_rng(seed)
        self.n_actors, self.bad, self.bad_at = n_actors, bad, bad_at
        self.seen: list[np.ndarray] = []

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        self.seen += [np.array(subtasks), np.array(contexts)]
        if event == self.bad_at:
            return self.bad
        free = np.ones((len(subtasks), self.n_actors), bool) if available is None else available
        keys = np.where(free, self.rng.random(free.shape), -1.0)
        return keys.argmax(axis=1), self.rng.choice([0.25, 1.0], size=len(subtasks))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        self.seen += [np.array(actors), np.array(rewards)]


def _model(cap: bool = False, column: bool = False) -> RequestModel:
    humans = {"proficiency_step": 0.25}
    if cap:  # 1.0 + 2 * 0.25 is exactly the cap: the tie of np.minimum
        humans["proficiency_cap"] = 1.5
    actor = [*ACTOR_FEATURES, "proficiency"] if column else ACTOR_FEATURES
    return RequestModel(
        small_scenario(subtasks=J, humans=humans, context={"actor": actor, "shared": ["season"]})
    )


def _block(model: RequestModel, seed: int, events: int = E, lanes: int = R):
    """Random requests ``(events, lanes, ...)``: rewards that tie often (few distinct
    values), some NaN and infinite (a zero cost, a NaN benefit), masks, noise."""
    rng = np.random.default_rng(seed)
    A, d = model.n_actors, len(model.actor_features)
    shape = (events, lanes, A)
    base = rng.choice([0.0, 1.0, 2.0, 0.3], size=shape)
    spread = rng.random(shape) < 0.3
    base[spread] = rng.uniform(0.5, 3.0, size=spread.sum())
    cost = rng.choice([1.0, 2.0, 0.7], size=shape)
    cost[rng.random(shape) < 0.02] = 0.0  # inf, or nan where the benefit is zero too
    base[rng.random(shape) < 0.02] = np.nan
    masks = rng.random(shape) < 0.6
    masks[np.arange(events)[:, None], np.arange(lanes), rng.integers(A, size=shape[:2])] = True
    return {
        "types": rng.integers(J, size=(events, lanes)),
        "base": base,
        "cost": cost,
        "noise": rng.normal(0.0, 0.5, size=shape),
        "masks": masks,
        "context": rng.uniform(size=(events, lanes, A, d)),
        "z": rng.uniform(size=(events, lanes, 1)),
    }


def _bits(kernel: DecisionKernel) -> list[bytes]:
    n = kernel.n_decisions
    return [
        kernel._ints[:, :n].tobytes(),
        kernel._floats[:, :n].tobytes(),
        kernel._proficiency.tobytes(),
    ]


def _run(model, block, use_kernel, lanes, noisy, masked, events=E) -> DecisionKernel:
    kernel = DecisionKernel(model, R, lanes, "chooser", capacity=16, use_kernel=use_kernel)
    assert (kernel.kernels is not None) == use_kernel
    # proficiencies no scenario starts from, for np.minimum's NaN and inf
    kernel._proficiency[0, :, 1] = np.nan
    kernel._proficiency[1, :, 2] = np.inf
    for e in range(events):
        kernel.decide(
            block["types"][e],
            block["base"][e],
            block["cost"][e],
            block["context"][e],
            block["z"][e],
            e,
            0.5 * e,
            block["noise"][e] if noisy else None,
            block["masks"][e] if masked else None,
        )
    return kernel


@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("masked", [False, True])
@pytest.mark.parametrize("cap", [False, True])
@pytest.mark.parametrize("column", [False, True])
def test_a_policys_requests_give_the_numpy_codes_bits(noisy, masked, cap, column) -> None:
    model = _model(cap, column)
    block = _block(model, seed=11)
    ran = {}
    for use_kernel in (False, True):
        lanes = Chooser(model.n_actors, seed=3)
        ran[use_kernel] = (_run(model, block, use_kernel, lanes, noisy, masked), lanes)
    (numpy_kernel, numpy_lanes), (kernel, lanes) = ran[False], ran[True]
    assert _bits(kernel) == _bits(numpy_kernel)
    assert len(lanes.seen) == len(numpy_lanes.seen) == 4 * E
    for seen, numpy_seen in zip(lanes.seen, numpy_lanes.seen, strict=True):
        assert seen.dtype == numpy_seen.dtype and seen.tobytes() == numpy_seen.tobytes()
    # the cases the blocks are meant to hold did occur
    rewards = kernel._rows["reward"][:E]
    assert np.isnan(rewards).any() and np.isinf(rewards).any()
    if cap:
        assert (kernel._proficiency == 1.5).any()  # inf capped, NaN kept, as np.minimum does
        assert np.nanmax(kernel._proficiency) == 1.5 and np.isnan(kernel._proficiency).any()
    if column:
        assert not np.array_equal(lanes.seen[1][..., -1], block["context"][0][..., -1])


def test_a_nan_cap_is_taken_as_np_minimum_takes_it() -> None:
    model = _model(cap=True)
    block = _block(model, seed=6)
    kernels = []
    for use_kernel in (False, True):
        kernel = DecisionKernel(model, R, None, use_kernel=use_kernel)
        kernel.cap = np.nan  # no scenario has one: where the cap is chosen on a tie
        kernel.decide_oracle(RequestColumns(block["types"], block["base"], block["cost"], None))
        kernels.append(kernel)
    assert _bits(kernels[1]) == _bits(kernels[0])
    assert np.isnan(kernels[1]._proficiency).any()


@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("cap", [False, True])
def test_the_oracles_pass_gives_the_numpy_codes_bits(noisy, cap) -> None:
    model = _model(cap)
    block = _block(model, seed=5)
    columns = RequestColumns(
        block["types"], block["base"], block["cost"], block["noise"] if noisy else None
    )
    kernels = {}
    for use_kernel in (False, True):
        # capacity below the tape: the records grow during the pass
        kernels[use_kernel] = DecisionKernel(model, R, None, capacity=3, use_kernel=use_kernel)
        kernels[use_kernel].decide_oracle(columns)
        kernels[use_kernel].decide_oracle(columns)  # from where the first pass stopped
    assert kernels[True].n_decisions == 2 * E
    assert _bits(kernels[True]) == _bits(kernels[False])
    np.testing.assert_array_equal(kernels[True].best_counts, kernels[False].best_counts)


def test_the_oracle_with_masks_gives_the_numpy_codes_bits() -> None:
    model = _model(cap=True)
    block = _block(model, seed=8)
    block["masks"][::7, 2] = False  # no actor free: every reward is -inf, the first wins
    runs = [_run(model, block, use, None, True, True) for use in (False, True)]
    assert _bits(runs[1]) == _bits(runs[0])
    assert (runs[1]._rows["oracle_actor"][:E:7, 2] == 0).all()


def _refusal(model, block, use_kernel, bad) -> tuple[str, list[bytes]]:
    lanes = Chooser(model.n_actors, seed=3, bad=bad, bad_at=9)
    try:
        kernel = _run(model, block, use_kernel, lanes, True, True, events=12)
    except PolicyError as error:
        return str(error), []
    return "", _bits(kernel)


def _answer(actors, probabilities=None):
    probabilities = np.full(R, 0.5) if probabilities is None else probabilities
    return np.asarray(actors), np.asarray(probabilities)


@pytest.mark.parametrize(
    "bad",
    [
        _answer([0, 1, 2, 3, 4, 0, 1]),  # actor 4 of 4
        _answer([0, -1, 2, 3, 0, 0, 1]),
        _answer([0, 0, 0, 0, 0, 0, 0]),  # some of them busy
        _answer([0] * R, [0.5, 0.5, np.nan, 0.5, 0.5, 0.5, 0.5]),
        _answer([0] * R, [0.5, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5]),
        _answer([0] * R, [0.5, 0.5, 0.5, 1.5, 0.5, 0.5, 0.5]),
        _answer([0] * R, [0.5, 0.5, 0.5, 0.5, np.inf, 0.5, 0.5]),
        _answer(np.ones(R, np.int32), np.ones(R, np.float32)),  # other dtypes
        ([0] * R, [1.0] * R),  # lists
        _answer([0] * (R - 1)),  # one lane short
        _answer([0.0] * R),  # float actors
    ],
)
def test_a_bad_answer_is_refused_in_the_same_words(bad) -> None:
    model = _model()
    block = _block(model, seed=2)
    block["masks"][9] = True
    block["masks"][9, [2, 5], 0] = False
    message, bits = _refusal(model, block, True, bad)
    assert (message, bits) == _refusal(model, block, False, bad)
    if isinstance(bad[0], np.ndarray) and bad[0].dtype == np.int32:
        assert not message and bits  # valid answers in other dtypes are taken
    else:
        assert "'chooser' returned" in message and "at event 9 of run" in message


def test_an_unknown_subtask_is_refused_before_any_write() -> None:
    model = _model()
    block = _block(model, seed=4)
    kernel = DecisionKernel(model, R, None)
    before = kernel._proficiency.copy()
    subtasks = block["types"][0].copy()
    subtasks[R - 1] = J
    args = (block["base"][0], block["cost"][0], block["context"][0], block["z"][0], 0, 0.0)
    with pytest.raises(IndexError, match="one of the 3 subtask types"):
        kernel.decide(subtasks, *args)
    assert kernel.n_decisions == 0 and kernel._proficiency.tobytes() == before.tobytes()
    columns = RequestColumns(block["types"].copy(), block["base"], block["cost"], None)
    columns.types[5, 0] = -1
    with pytest.raises(IndexError, match="one of the 3 subtask types"):
        kernel.decide_oracle(columns)
    assert kernel.n_decisions == 5  # the requests before it were decided


def oracle_digest(use_kernel: bool) -> str:
    """The records of an oracle's pass over a random block, hashed (tests/test_compiled.py
    runs it in fresh interpreters, with the kernel's cache damaged or unwritable)."""
    model = _model(cap=True)
    block = _block(model, seed=1, events=30)
    kernel = DecisionKernel(model, R, None, use_kernel=use_kernel)
    assert (kernel.kernels is not None) == use_kernel
    with np.errstate(divide="ignore", invalid="ignore"):  # the block's zero costs
        kernel.decide_oracle(RequestColumns(block["types"], block["base"], block["cost"], None))
    return hashlib.sha256(b"".join(_bits(kernel))).hexdigest()


def _block_columns(scenario) -> list[dict[str, np.ndarray]]:
    return [result.columns for result in run_block(scenario, [0, 1, 2])]


def _same_columns(a: list[dict], b: list[dict]) -> None:
    for one, other in zip(a, b, strict=True):
        assert one.keys() == other.keys()
        for key, values in one.items():
            if isinstance(values, np.ndarray):
                assert values.tobytes() == other[key].tobytes(), key
            else:  # the labels of the coded columns
                assert values == other[key], key


def test_without_numba_the_numpy_code_runs_the_same_ledger(monkeypatch) -> None:
    scenario = small_scenario(  # noise, a cap, the proficiency column; native and scalar lanes
        humans={"proficiency_cap": 1.3},
        context={"actor": [*ACTOR_FEATURES, "proficiency"], "shared": ["season"]},
        rewards={"noise_sd": 0.5},
        policies=[{"name": "random"}, {"name": "informed_static"}, {"name": "softmax"}],
    )
    compiled = _block_columns(scenario)
    hide_numba(monkeypatch)
    kernel_module.compiled_kernels.cache_clear()
    try:
        assert kernel_module.compiled_kernels() is None
        _same_columns(_block_columns(scenario), compiled)
    finally:
        kernel_module.compiled_kernels.cache_clear()


def test_a_kernel_that_fails_to_load_falls_back_with_a_warning(monkeypatch) -> None:
    from mission.engine import decide_kernel

    def broken() -> None:
        raise OSError("llvmlite: cannot load the shared library")

    scenario = small_scenario()
    compiled = _block_columns(scenario)
    monkeypatch.setattr(decide_kernel, "warm_up", broken)
    kernel_module.compiled_kernels.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="engine decides without its compiled kernel"):
            assert kernel_module.compiled_kernels() is None
        _same_columns(_block_columns(scenario), compiled)
    finally:
        kernel_module.compiled_kernels.cache_clear()
