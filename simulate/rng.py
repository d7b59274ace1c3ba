"""`np.random.default_rng(seed)` for each of many seeds, without building each one.

Every frame draws its noise from its own generator, `default_rng(frame_seed)`, so that a
frame's noise depends on its seed alone. Building one costs 12-60 us (SeedSequence hashes
the seed in a Python-level loop, then PCG64 seeds itself from it), 2-4 % of a frame. Here
the hashing runs vectorised over a sequence's seeds at once, and one Generator is given
each frame's PCG64 state in turn: the same streams, bit for bit.

The two steps written out, as numpy documents and implements them:
- SeedSequence (numpy.random.bit_generator): the seed as little-endian 32-bit words is
  hashed into a pool of four words, which `generate_state(4, np.uint64)` expands;
- PCG64 (numpy.random._pcg64): `pcg64_set_seed` takes those four words as a 128-bit state
  seed and increment (high word first) and runs `pcg_setseq_128_srandom_r`.
A mismatch with numpy, checked on a few seeds once per process, falls back to default_rng.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_MASK32, _MASK128 = (1 << 32) - 1, (1 << 128) - 1
_POOL = 4
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341


def _hash_constants(count: int, init: int, mult: int) -> list[int]:
    """The hash constant before each of `count` hash steps (the same for every seed)."""
    out, h = [], init
    for _ in range(count):
        out.append(h)
        h = (h * mult) & _MASK32
    return out


def _pool(words: np.ndarray) -> np.ndarray:
    """SeedSequence's mixed pool (n, 4) uint32 for entropy words (n, w) uint32, w <= 4."""
    n, w = words.shape
    # hashmix(value, h): value ^= h; h *= MULT_A; value *= h; value ^= value >> 16. The
    # constant advances once per call: 4 filling calls, then 12 in the mixing loops.
    consts = iter(_hash_constants(_POOL + _POOL * (_POOL - 1), _INIT_A, _MULT_A))

    def hashmix(value: np.ndarray) -> np.ndarray:
        h = next(consts)
        value = (value ^ np.uint32(h)) * np.uint32((h * _MULT_A) & _MASK32)
        return value ^ (value >> np.uint32(16))

    def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        r = np.uint32(_MIX_L) * x - np.uint32(_MIX_R) * y
        return r ^ (r >> np.uint32(16))

    zero = np.zeros(n, np.uint32)
    pool = [hashmix(words[:, i] if i < w else zero) for i in range(_POOL)]
    for src in range(_POOL):
        for dst in range(_POOL):
            if src != dst:
                pool[dst] = mix(pool[dst], hashmix(pool[src]))
    return np.stack(pool, axis=1)


def _state_words(pool: np.ndarray) -> np.ndarray:
    """generate_state(4, np.uint64) of each pool: (n, 4) uint64."""
    out = np.empty((len(pool), 8), np.uint32)
    for i, h in enumerate(_hash_constants(8, _INIT_B, _MULT_B)):
        v = (pool[:, i % _POOL] ^ np.uint32(h)) * np.uint32((h * _MULT_B) & _MASK32)
        out[:, i] = v ^ (v >> np.uint32(16))
    return out.astype("<u4").view("<u8").astype(np.uint64)


def pcg64_states(seeds: Sequence[int] | np.ndarray) -> list[tuple[int, int]]:
    """(state, inc) of the PCG64 that `default_rng(seed)` starts from, for each seed in
    [0, 2**128)."""
    seeds = [int(s) for s in seeds]
    if any(not 0 <= s < 1 << 128 for s in seeds):
        raise ValueError("seeds must lie in [0, 2**128)")
    # The seed as 32-bit words, least significant first (one word for 0), grouped by count.
    if all(s < 1 << 64 for s in seeds):
        u = np.array(seeds, dtype=np.uint64)
        words = np.stack([u & np.uint64(_MASK32), u >> np.uint64(32)], axis=1).astype(np.uint32)
        counts = np.where(words[:, 1] > 0, 2, 1)
    else:
        counts = np.array([max(1, -(-s.bit_length() // 32)) for s in seeds], dtype=np.int64)
        words = np.array([[(s >> (32 * k)) & _MASK32 for k in range(_POOL)] for s in seeds], np.uint32)
    rows = np.empty((len(seeds), 4), np.uint64)
    for w in np.unique(counts).tolist():
        idx = np.flatnonzero(counts == w)
        rows[idx] = _state_words(_pool(words[idx, :w]))
    states = []
    for a, b, c, d in rows.tolist():
        seed128, inc = (a << 64) | b, (((c << 64) | d) << 1 | 1) & _MASK128
        # pcg_setseq_128_srandom_r: from state 0, one step (0 * mult + inc), add the seed, one more step.
        states.append((((inc + seed128) * _PCG_MULT + inc) & _MASK128, inc))
    return states


def _matches_numpy() -> bool:
    """Whether a PCG64 given these states draws what `PCG64(seed)` draws (the whole path,
    the state dict's format included), for seeds of one to four words."""
    seeds = [0, 1, 12345, _MASK32, 1 << 32, (1 << 63) - 1, (1 << 64) - 1, 2**62 + 77, (1 << 96) + 5, (1 << 128) - 1]
    bits = np.random.PCG64(0)
    try:
        for seed, (state, inc) in zip(seeds, pcg64_states(seeds)):
            bits.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc}, "has_uint32": 0,
                          "uinteger": 0}
            if not np.array_equal(bits.random_raw(4), np.random.PCG64(seed).random_raw(4)):
                return False
    except (KeyError, TypeError, ValueError):     # a numpy whose PCG64 state looks otherwise
        return False
    return True


_CHECKED: bool | None = None


class FrameGenerators:
    """`default_rng(seeds[k])` for k = 0, 1, ...: one Generator, given seed k's state on
    each call (so the previous frame's generator is spent once the next is asked for)."""

    def __init__(self, seeds: Sequence[int] | np.ndarray):
        global _CHECKED
        if _CHECKED is None:
            _CHECKED = _matches_numpy()
        self._seeds = [int(s) for s in seeds]
        self._states = pcg64_states(self._seeds) if _CHECKED else None
        self._bits = np.random.PCG64(0)
        self._gen = np.random.Generator(self._bits)
        self._state = {"bit_generator": "PCG64", "state": None, "has_uint32": 0, "uinteger": 0}

    def __call__(self, k: int) -> np.random.Generator:
        if self._states is None:
            return np.random.default_rng(self._seeds[k])
        state, inc = self._states[k]
        self._state["state"] = {"state": state, "inc": inc}
        self._bits.state = self._state
        return self._gen
