"""motions.rotations_torch against scipy's Rotation, hand-worked cases and float64 gradients."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from motions.rotations_torch import _SMALL_ANGLE, axis_angle_to_matrix, matrix_to_axis_angle


def _random_rotvecs(n, seed=0):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, size=(n, 1))
    return axis * angle


def test_axis_angle_to_matrix_matches_scipy():
    rv = np.concatenate([_random_rotvecs(200), [[0, 0, 0], [1e-5, -2e-5, 0], [0, 0, np.pi]]])
    got = axis_angle_to_matrix(torch.from_numpy(rv)).numpy()
    np.testing.assert_allclose(got, Rotation.from_rotvec(rv).as_matrix(), atol=1e-12)


def test_axis_angle_hand_case():
    # 90 degrees about z maps x to y.
    r = axis_angle_to_matrix(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64))
    np.testing.assert_allclose(r.numpy(), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_matrix_to_axis_angle_matches_scipy_including_near_pi_and_zero():
    rv = _random_rotvecs(300, seed=1)
    near_pi = _random_rotvecs(50, seed=2)
    near_pi *= (np.pi - 1e-7) / np.linalg.norm(near_pi, axis=1, keepdims=True)
    tiny = _random_rotvecs(20, seed=3) * 1e-8
    rv = np.concatenate([rv, near_pi, tiny, np.zeros((1, 3))])
    mats = Rotation.from_rotvec(rv).as_matrix()
    got = matrix_to_axis_angle(torch.from_numpy(mats)).numpy()
    # Compare as rotations: near pi the vector may flip sign legitimately.
    back = Rotation.from_rotvec(got).as_matrix()
    np.testing.assert_allclose(back, mats, atol=1e-9)
    away = np.linalg.norm(rv, axis=1) < 3.0
    np.testing.assert_allclose(got[away], rv[away], atol=1e-9)
    assert np.all(np.linalg.norm(got, axis=1) <= np.pi + 1e-9)


@pytest.mark.parametrize("angle", [1e-5, 0.9 * _SMALL_ANGLE, 1.1 * _SMALL_ANGLE, 1.0])
def test_gradients_finite_difference(angle):
    """On both sides of the switch to the Taylor series and away from it."""
    aa = torch.from_numpy(_random_rotvecs(4, seed=6))
    aa = (aa / aa.norm(dim=1, keepdim=True) * angle).requires_grad_()
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))
    rv = aa.detach().numpy()
    np.testing.assert_allclose(axis_angle_to_matrix(aa).detach().numpy(), Rotation.from_rotvec(rv).as_matrix(),
                               atol=1e-15)


def _jacobians(aa: torch.Tensor) -> torch.Tensor:
    """(N, 3) -> (N, 9, 3): each rotation vector's Jacobian of its matrix."""
    aa = aa.clone().requires_grad_()
    flat = axis_angle_to_matrix(aa).reshape(-1, 9)
    return torch.stack([torch.autograd.grad(flat[:, i].sum(), aa, retain_graph=True)[0] for i in range(9)], 1)


def test_float32_gradient_near_zero_angle_agrees_with_float64():
    # Just above the switch the exact formula's 1 - cos has lost most of its float32
    # digits; the switch sits where that costs at most ~1e-5 of the Jacobian (a switch
    # at 1e-4 gave 1.1e-4).
    d = torch.from_numpy(_random_rotvecs(500, seed=7))
    d = d / d.norm(dim=1, keepdim=True)
    for angle in np.geomspace(1e-6, 0.3, 24).tolist() + [1.05 * _SMALL_ANGLE]:
        aa32 = (d * angle).float()
        err = (_jacobians(aa32).double() - _jacobians(aa32.double())).abs().max()
        assert err < 3e-5, angle


def test_zero_rotation_gradient_is_finite():
    aa = torch.zeros(2, 3, requires_grad=True)
    axis_angle_to_matrix(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()
