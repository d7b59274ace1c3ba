"""simulate.memo.ByIdentity: values by the object's identity, the oldest going first."""

from __future__ import annotations

import numpy as np

from simulate.memo import ByIdentity


def test_values_are_kept_per_object_and_rebuilt_when_no_longer_valid():
    calls = []

    def build(a):
        calls.append(a)
        return float(a.sum())

    cache = ByIdentity(2)
    a, b, c = np.ones(3), np.zeros(3), np.full(3, 2.0)
    assert cache.get(a, build) == 3.0 and cache.get(a, build) == 3.0 and len(calls) == 1
    assert cache.get(np.ones(3), build) == 3.0 and len(calls) == 2      # an equal array is another object
    cache.get(b, build)
    cache.get(c, build)                                                 # three entries: a's goes
    assert cache.get(c, build) == 6.0 and len(calls) == 4
    cache.get(a, build)
    assert len(calls) == 5
    a[0] = 5.0                                                          # changed in place
    assert cache.get(a, build) == 3.0                                   # no check asked for: kept
    assert cache.get(a, build, valid=lambda v: v == float(a.sum())) == 7.0 and len(calls) == 6
