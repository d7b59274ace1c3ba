"""Shared fixtures of the model tests: human-sized point clouds and a one-thread torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch


def human_like_clouds(b: int, n_out: int = 512, seed: int = 0) -> np.ndarray:
    """(b, n_out, 3) person-sized blobs of 30-450 points, fixed to n_out by the official
    repeat rule (each point repeated, then the first rows again), so they hold many
    duplicates as real LiDARCap frames do."""
    rng = np.random.default_rng(seed)
    clouds = []
    for _ in range(b):
        n = int(rng.integers(30, 450))
        p = rng.normal(size=(n, 3)) * [0.15, 0.12, 0.45]
        if n < n_out:
            rep = np.repeat(p, n_out // n, axis=0)
            p = np.concatenate([rep, rep[: n_out % n]])
        else:
            p = p[rng.integers(0, n, n_out)]
        clouds.append(p)
    return np.stack(clouds)


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Small test tensors on the shared 2-core machine: a second OpenMP thread waiting
    on a busy core made these steps up to 16x slower, one thread never is."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
