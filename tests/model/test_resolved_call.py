"""esail_ros.resolved_call: a compiled function called through the overload its
arguments resolved to gives what the dispatcher gives, for every combination of types."""

from typing import NamedTuple

import numpy as np
from numba import njit

from esail_ros.resolved_call import ResolvedCall


class Pair(NamedTuple):
    a: np.ndarray
    b: np.ndarray


@njit
def _weighted(record, x, scale):
    return (record.a * x).sum() * scale + record.b.sum()


def test_every_combination_of_types_gives_what_the_dispatcher_gives():
    call = ResolvedCall(_weighted, held=(0,))
    floats = Pair(np.arange(3.0), np.ones(2))
    ints = Pair(np.arange(3), np.ones(2, dtype=np.int64))
    x = np.array([0.5, 1.5, 2.5])
    cases = [(floats, x, 2.0), (floats, x, 3), (ints, x, 2.0), (floats, x[::-1], 2.0),
             (ints, np.array([1, 2, 3]), 1), (floats, x, 2.0), (ints, x, 0.5)]
    for _ in range(2):  # the second round through the overloads kept
        for args in cases:
            got, want = call(*args), _weighted(*args)
            assert type(got) is type(want) and got == want
    # one overload per combination: floats/ints records, contiguous or not, int or float
    assert len(call._entries) == len(_weighted.overloads)


def test_a_held_record_is_fingerprinted_once_and_a_new_one_again():
    call = ResolvedCall(_weighted, held=(0,))
    rec = Pair(np.arange(3.0), np.ones(2))
    x = np.ones(3)
    for _ in range(3):
        assert call(rec, x, 1.0) == 5.0
    assert len(call._held_fingerprints) == 1
    other = Pair(np.arange(3), np.ones(2, dtype=np.int64))  # other types, same shape
    assert call(other, x, 1.0) == 5.0 and len(call._held_fingerprints) == 2
    for k in range(2 * ResolvedCall.HELD_KEPT):  # bounded
        assert call(Pair(np.full(3, float(k)), np.zeros(2)), x, 1.0) == 3.0 * k
    assert len(call._held_fingerprints) <= ResolvedCall.HELD_KEPT


def test_what_numba_cannot_fingerprint_goes_through_the_dispatcher():
    @njit
    def first(s, x):
        return len(s) + x

    call = ResolvedCall(first, held=())
    assert call("abc", 1) == 4 and call("ab", 2) == 4
    assert call._entries == {}
