"""train.rotations: the official 6D convention by hand, round trips against scipy, gradients."""

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from train.rotations import matrix_to_rot6d, pose_to_rotmats, rot6d_to_matrix, rotmats_to_pose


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
    mats = torch.from_numpy(Rotation.random(100, random_state=4).as_matrix())
    np.testing.assert_allclose(rot6d_to_matrix(matrix_to_rot6d(mats)).numpy(), mats.numpy(), atol=1e-12)
    np.testing.assert_allclose(matrix_to_rot6d(mats).numpy(),
                               mats[:, :, :2].numpy().reshape(100, 6), atol=0)


def test_pose_round_trip_shapes():
    pose = torch.from_numpy(Rotation.random(2 * 3 * 24, random_state=5).as_rotvec().reshape(2, 3, 72) * 0.9)
    rot = pose_to_rotmats(pose)
    assert rot.shape == (2, 3, 24, 3, 3)
    np.testing.assert_allclose(rotmats_to_pose(rot).numpy(), pose.numpy(), atol=1e-9)


def test_rot6d_gradients_finite_difference():
    x = torch.randn(4, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64).requires_grad_()
    assert torch.autograd.gradcheck(rot6d_to_matrix, (x,))
