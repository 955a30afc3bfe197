"""The pieces of the vector env's step that run every call: the random streams against their
written definition (SplitMix64), action checking across integer dtypes, and which rows
``replace_rows`` may write in place."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.classic.cartpole import CartPole
from envs.core import SMALL_COLUMN_BYTES, replace_rows
from envs.random import BatchRandom, mix64

MASK = (1 << 64) - 1
GOLDEN = 0x9E3779B97F4A7C15


def splitmix_finaliser(z: int) -> int:
    """SplitMix64's output function (Steele, Lea, Flood 2014), in Python integers."""
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return z ^ (z >> 31)


def draw(seed: int, env: int, counter: int, position: int) -> int:
    """The module docstring's definition: key_i = mix(mix(seed) + golden * (i + 1)), draw =
    mix(key + golden * (counter * 2**16 + position))."""
    key = splitmix_finaliser((splitmix_finaliser(seed) + GOLDEN * (env + 1)) & MASK)
    return splitmix_finaliser((key + GOLDEN * (counter * (1 << 16) + position)) & MASK)


def test_mix64_is_splitmix64():
    # SplitMix64 seeded with 0 first outputs 0xE220A8397B1DCDAF: its state after one step is golden.
    assert int(mix64(np.array([GOLDEN], np.uint64))[0]) == 0xE220A8397B1DCDAF


def test_draws_follow_their_definition_for_batches_and_subsets():
    rng = BatchRandom(7, 5)
    first = rng.bits()  # counter 0 of every env
    np.testing.assert_array_equal(first, np.array([draw(7, i, 0, 0) for i in range(5)], np.uint64))
    second = rng.bits((3,))  # counter 1, three positions
    expected = [[draw(7, i, 1, p) for p in range(3)] for i in range(5)]
    np.testing.assert_array_equal(second, np.array(expected, np.uint64))
    # A subset advances only its own envs' counters, given as indices or as a mask.
    sub = rng.subset(np.array([1, 3])).bits((2,))
    np.testing.assert_array_equal(sub, np.array([[draw(7, i, 2, p) for p in range(2)] for i in (1, 3)], np.uint64))
    masked = rng.subset(np.array([False, True, False, False, False])).bits()
    np.testing.assert_array_equal(masked, np.array([draw(7, 1, 3, 0)], np.uint64))
    nested = rng.subset(np.array([0, 2, 4])).subset(np.array([2])).bits()  # env 4, still at counter 2
    np.testing.assert_array_equal(nested, np.array([draw(7, 4, 2, 0)], np.uint64))
    everyone = rng.bits()
    np.testing.assert_array_equal(everyone, np.array([draw(7, i, c, 0) for i, c in enumerate((2, 4, 2, 3, 3))],
                                                     np.uint64))


@pytest.mark.parametrize("dtype", [np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint32, np.uint64])
def test_actions_of_every_integer_dtype_are_checked_and_returned_as_int64(dtype):
    task = CartPole()
    actions = task.check_actions(np.array([0, 1, 1], dtype), 3)
    assert actions.dtype == np.int64 and actions.tolist() == [0, 1, 1]
    with pytest.raises(ValueError, match="action 2 .*0..1"):
        task.check_actions(np.array([0, 2, 1], dtype), 3)
    too_big = np.iinfo(dtype).max  # uint64's largest wraps to -1 as int64: still rejected
    with pytest.raises(ValueError, match=f"action {too_big} "):
        task.check_actions(np.array([too_big, 0, 0], dtype), 3)
    if np.issubdtype(dtype, np.signedinteger):
        with pytest.raises(ValueError, match="action -1 "):
            task.check_actions(np.array([0, 0, -1], dtype), 3)


@dataclasses.dataclass(frozen=True)
class Columns:
    small: np.ndarray
    large: np.ndarray


def test_replace_rows_writes_in_place_only_large_columns_nothing_else_holds():
    n = SMALL_COLUMN_BYTES // 8 + 1  # float64: the large column is just past the threshold
    state = Columns(small=np.zeros(4), large=np.zeros(n))
    rows = Columns(small=np.ones(1), large=np.ones(1))
    fresh = replace_rows(state, np.array([2]), rows, in_place_unless_shared_with=(Columns(np.zeros(4), np.zeros(n)),))
    assert fresh.large is state.large and state.large[2] == 1  # a fresh large column: written in place
    assert fresh.small is not state.small and state.small[2] == 0  # a small one: always copied
    # A large column that an output holds (here through a view) is copied, and the output kept.
    state = Columns(small=np.zeros(4), large=np.zeros(n))
    handed_out = state.large[:10]
    fresh = replace_rows(state, np.array([2]), rows, in_place_unless_shared_with=(handed_out,))
    assert fresh.large is not state.large and handed_out[2] == 0 and fresh.large[2] == 1
    # Without the shared arrays nothing is written in place.
    fresh = replace_rows(state, np.array([3]), rows)
    assert state.large[3] == 0 and fresh.large[3] == 1
