"""Rotation conversions in torch, the differentiable twin of `motions.rotations`.

Axis-angle, matrices and unit quaternions (w, x, y, z), batched over leading
dimensions; rotation matrices act on column vectors. Every function is differentiable,
`axis_angle_to_matrix` also at and near zero angle.
"""

from __future__ import annotations

import torch

# Below this angle (rad) the Rodrigues coefficients switch to their Taylor series.
# Measured against 50-digit references: at 1e-3 the series' truncation and the exact
# formula's rounding (1 - cos loses digits as the angle shrinks) meet in float64, both
# about 3e-14 on the Jacobian; in float32 the Jacobian just above the switch is off by
# at most 1.1e-5 (1.1e-4 for a switch at 1e-4). Values agree to float resolution either way.
_SMALL_ANGLE = 1e-3


def axis_angle_to_matrix(aa: torch.Tensor) -> torch.Tensor:
    """(..., 3) axis-angle (rotation vector, rad) -> (..., 3, 3) rotation matrices."""
    if aa.shape[-1] != 3:
        raise ValueError(f"axis_angle_to_matrix: expected (..., 3), got {tuple(aa.shape)}")
    theta2 = (aa * aa).sum(-1, keepdim=True)
    small = theta2 < _SMALL_ANGLE ** 2
    # Guarded so that neither branch produces NaN (or NaN gradients) at theta = 0.
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*aa.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(k)
    a = a[..., None]
    b = b[..., None]
    return eye + a * k + b * (k @ k)


def matrix_to_quaternion(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (w, x, y, z) with w >= 0."""
    if mat.shape[-2:] != (3, 3):
        raise ValueError(f"matrix_to_quaternion: expected (..., 3, 3), got {tuple(mat.shape)}")
    m = mat.reshape(-1, 3, 3)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    # Four candidate solutions, each well conditioned when its leading component is
    # large (Shepperd's method); pick per matrix the one with the largest component.
    cands = torch.stack([
        torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
        torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
        torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
        torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
    ], dim=1)  # (M, 4 candidates, 4)
    lead = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                        1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    best = lead.argmax(-1)
    q = cands[torch.arange(m.shape[0], device=m.device), best]
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[:, :1] < 0, -q, q)
    return q.reshape(*mat.shape[:-2], 4)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3) axis-angle with angle in [0, pi]."""
    q = torch.where(q[..., :1] < 0, -q, q)
    w, v = q[..., :1], q[..., 1:]
    s = v.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, w)
    small = s < 1e-6
    # angle / s -> 2 / w as s -> 0.
    factor = torch.where(small, 2.0 / w.clamp_min(1e-12), angle / torch.where(small, torch.ones_like(s), s))
    return v * factor


def matrix_to_axis_angle(mat: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 3) axis-angle (angle in [0, pi])."""
    return quaternion_to_axis_angle(matrix_to_quaternion(mat))
