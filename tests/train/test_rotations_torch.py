"""train.rotations against scipy's Rotation and hand-worked cases."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from train.rotations import (axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d,
                             pose_to_rotmats, rot6d_to_matrix, rotmats_to_pose)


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


def test_rot6d_official_convention_by_hand():
    # a1 = (x0, x2, x4) = (0, 1, 0), a2 = (x1, x3, x5) = (1, 0, 0); b3 = a1 x a2 = (0, 0, -1).
    r = rot6d_to_matrix(torch.tensor([0.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(r.numpy(), [[0, 1, 0], [1, 0, 0], [0, 0, -1]], atol=1e-7)
    # Non-orthogonal input: a1 = (2, 0, 0) -> b1 = x; a2 = (1, 3, 0) -> b2 = y.
    r = rot6d_to_matrix(torch.tensor([2.0, 1.0, 0.0, 3.0, 0.0, 0.0]))
    np.testing.assert_allclose(r.numpy(), np.eye(3), atol=1e-7)


def test_rot6d_orthonormal_and_round_trip():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(500, 6, generator=g, dtype=torch.float64)
    r = rot6d_to_matrix(x)
    eye = torch.eye(3, dtype=torch.float64).expand(500, 3, 3)
    np.testing.assert_allclose((r.transpose(-1, -2) @ r).numpy(), eye.numpy(), atol=1e-12)
    np.testing.assert_allclose(torch.linalg.det(r).numpy(), np.ones(500), atol=1e-12)
    # The first column is a1 normalised (Gram-Schmidt keeps its direction).
    a1 = x[:, [0, 2, 4]]
    np.testing.assert_allclose(r[:, :, 0].numpy(), (a1 / a1.norm(dim=1, keepdim=True)).numpy(), atol=1e-12)
    mats = torch.from_numpy(Rotation.from_rotvec(_random_rotvecs(100, seed=4)).as_matrix())
    np.testing.assert_allclose(rot6d_to_matrix(matrix_to_rot6d(mats)).numpy(), mats.numpy(), atol=1e-12)
    np.testing.assert_allclose(matrix_to_rot6d(mats).numpy(),
                               mats[:, :, :2].numpy().reshape(100, 6), atol=0)


def test_pose_round_trip_shapes():
    pose = torch.from_numpy(_random_rotvecs(2 * 3 * 24, seed=5).reshape(2, 3, 72) * 0.9)
    rot = pose_to_rotmats(pose)
    assert rot.shape == (2, 3, 24, 3, 3)
    np.testing.assert_allclose(rotmats_to_pose(rot).numpy(), pose.numpy(), atol=1e-9)


@pytest.mark.parametrize("scale", [1e-5, 1.0])
def test_gradients_finite_difference(scale):
    g = torch.Generator().manual_seed(1)
    aa = (torch.randn(4, 3, generator=g, dtype=torch.float64) * scale).requires_grad_()
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))
    x = torch.randn(4, 6, generator=g, dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(rot6d_to_matrix, (x,))


def test_zero_rotation_gradient_is_finite():
    aa = torch.zeros(2, 3, requires_grad=True)
    axis_angle_to_matrix(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()
