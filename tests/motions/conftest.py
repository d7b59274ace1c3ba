"""Fixtures shared by the motions tests: the tube body and its MuJoCo humanoid."""

from __future__ import annotations

import numpy as np
import pytest

from motions.body import load_body_model
from motions.mjcf import build_humanoid
from tests.fixtures.tube_body import tube_model


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    path = tmp_path_factory.mktemp("tube") / "tube.npz"
    np.savez(path, **tube_model())
    return load_body_model(path)


@pytest.fixture(scope="module")
def humanoid(body):
    return build_humanoid(body)
