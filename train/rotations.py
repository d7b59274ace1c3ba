"""The network's rotations: the 6D representation and SMPL poses as matrices, in torch.

The 6D convention is the one of the official LiDARCap code (Zhou et al. 2019 /
SPIN): the 6 numbers are a 3x2 matrix in row-major order, so its columns are
a1 = (x0, x2, x4) and a2 = (x1, x3, x5); Gram-Schmidt gives the columns of R.
All functions are batched over leading dimensions and differentiable.
"""

from __future__ import annotations

import torch

from motions.rotations_torch import axis_angle_to_matrix, matrix_to_axis_angle


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) 6D rotations (official row-major 3x2 convention) -> (..., 3, 3)."""
    if x.shape[-1] != 6:
        raise ValueError(f"rot6d_to_matrix: expected (..., 6), got {tuple(x.shape)}")
    m = x.reshape(*x.shape[:-1], 3, 2)
    a1, a2 = m[..., 0], m[..., 1]
    b1 = torch.nn.functional.normalize(a1, dim=-1)
    b2 = torch.nn.functional.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.linalg.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns, row-major, inverse of `rot6d_to_matrix`."""
    if mat.shape[-2:] != (3, 3):
        raise ValueError(f"matrix_to_rot6d: expected (..., 3, 3), got {tuple(mat.shape)}")
    return mat[..., :, :2].reshape(*mat.shape[:-2], 6)


def pose_to_rotmats(pose: torch.Tensor) -> torch.Tensor:
    """(..., 72) SMPL axis-angle pose -> (..., 24, 3, 3)."""
    if pose.shape[-1] != 72:
        raise ValueError(f"pose_to_rotmats: expected (..., 72), got {tuple(pose.shape)}")
    return axis_angle_to_matrix(pose.reshape(*pose.shape[:-1], 24, 3))


def rotmats_to_pose(rotmats: torch.Tensor) -> torch.Tensor:
    """(..., 24, 3, 3) -> (..., 72) SMPL axis-angle pose."""
    if rotmats.shape[-3:] != (24, 3, 3):
        raise ValueError(f"rotmats_to_pose: expected (..., 24, 3, 3), got {tuple(rotmats.shape)}")
    return matrix_to_axis_angle(rotmats).reshape(*rotmats.shape[:-3], 72)
