"""Per-frame generators: default_rng(seed)'s streams, bit for bit, without building each one."""

import numpy as np
import pytest

from simulate import rng

EDGE_SEEDS = [0, 1, 2, 12345, 2**32 - 1, 2**32, 2**32 + 1, 2**63 - 1, 2**64 - 1, 2**64, 2**96 + 5, 2**128 - 1]


def test_states_are_the_ones_numpy_seeds_pcg64_with():
    seeds = EDGE_SEEDS + np.random.default_rng(0).integers(0, 2**63, 200).tolist()
    for seed, (state, inc) in zip(seeds, rng.pcg64_states(seeds)):
        want = np.random.PCG64(seed).state["state"]
        assert (state, inc) == (want["state"], want["inc"]), seed
    with pytest.raises(ValueError, match=r"\[0, 2\*\*128\)"):
        rng.pcg64_states([-1])
    with pytest.raises(ValueError, match=r"\[0, 2\*\*128\)"):
        rng.pcg64_states([2**128])


@pytest.mark.parametrize("checked", [True, False])
def test_frame_generators_draw_default_rngs_streams(checked, monkeypatch):
    """In any order and more than once; with the check failed (a numpy whose seeding
    differs), through default_rng itself."""
    monkeypatch.setattr(rng, "_CHECKED", checked)
    seeds = np.random.default_rng(1).integers(0, 2**63, 20).tolist() + EDGE_SEEDS
    frames = rng.FrameGenerators(seeds)
    assert (frames._states is None) == (not checked)
    for k in [3, 0, 3, len(seeds) - 1, 7] + list(range(len(seeds))):
        got = frames(k)
        want = np.random.default_rng(seeds[k])
        np.testing.assert_array_equal(got.random(9), want.random(9))
        np.testing.assert_array_equal(got.standard_normal(5), want.standard_normal(5))
        np.testing.assert_array_equal(got.normal(0.0, 0.3, 4), want.normal(0.0, 0.3, 4))
        assert got.integers(0, 2**40) == want.integers(0, 2**40)


def test_the_check_catches_a_seeding_that_differs(monkeypatch):
    assert rng._matches_numpy()
    monkeypatch.setattr(rng, "pcg64_states", lambda seeds: [(12345, 3)] * len(seeds))
    assert not rng._matches_numpy()
