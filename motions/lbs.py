"""SMPL linear blend skinning in numpy (formats.md §8), batched over frames.

Kept as plain functions on arrays; `motions.body_torch` is the differentiable twin
and the tests hold the two to 1e-5.
"""

from __future__ import annotations

import numpy as np

from motions.rotations import axis_angle_to_matrix


def shaped_template(v_template: np.ndarray, shapedirs: np.ndarray, betas: np.ndarray) -> np.ndarray:
    """V_shaped = T̄ + Σ β_l S_l for betas (..., B) → (..., V, 3)."""
    B = betas.shape[-1]
    V = v_template.shape[0]
    offsets = betas.reshape(-1, B) @ shapedirs[:, :, :B].reshape(V * 3, B).T
    return v_template + offsets.reshape(betas.shape[:-1] + (V, 3))


def chain_transforms(rotmats: np.ndarray, joints: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """World transforms G (T, J, 4, 4) of the kinematic chain.

    rotmats (T, J, 3, 3) local rotations; joints (T, J, 3) rest joint positions.
    """
    T, J = rotmats.shape[:2]
    rel = joints.copy()
    rel[:, 1:] -= joints[:, parents[1:]]
    local = np.zeros((T, J, 4, 4))
    local[..., :3, :3] = rotmats
    local[..., :3, 3] = rel
    local[..., 3, 3] = 1.0
    G = np.empty_like(local)
    G[:, 0] = local[:, 0]
    for j in range(1, J):
        G[:, j] = G[:, parents[j]] @ local[:, j]
    return G


def lbs(v_template: np.ndarray, shapedirs: np.ndarray, posedirs: np.ndarray | None,
        J_regressor: np.ndarray, weights: np.ndarray, parents: np.ndarray,
        rotmats: np.ndarray, betas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose and shape the body.

    rotmats (T, J, 3, 3); betas (T, B) or (B,) shared by all frames; posedirs may be
    None when the model has no pose correctives. Returns vertices (T, V, 3) and
    the posed skeleton joints (T, J, 3), before any translation.
    """
    T, J = rotmats.shape[:2]
    V = v_template.shape[0]
    if betas.ndim == 1:
        v_shaped = np.broadcast_to(shaped_template(v_template, shapedirs, betas), (T, V, 3))
        rest_joints = np.broadcast_to(J_regressor @ v_shaped[0], (T, J, 3))
    else:
        v_shaped = shaped_template(v_template, shapedirs, betas)
        rest_joints = np.einsum("jv,tvc->tjc", J_regressor, v_shaped)
    if posedirs is not None:
        feat = (rotmats[:, 1:] - np.eye(3)).reshape(T, -1)
        v_posed = v_shaped + (feat @ posedirs.reshape(V * 3, -1).T).reshape(T, V, 3)
    else:
        v_posed = v_shaped
    G = chain_transforms(rotmats, np.ascontiguousarray(rest_joints), parents)
    # A_j = G_j · [I | −J_j]: skinning transforms relative to the rest pose.
    A = G[..., :3, :].copy()
    A[..., :, 3] -= np.einsum("tjab,tjb->tja", G[..., :3, :3], rest_joints)
    # One BLAS call blends the 3×4 transforms of all frames: (V, J) @ (J, T·12).
    blend = (weights @ A.transpose(1, 0, 2, 3).reshape(J, T * 12)).reshape(V, T, 3, 4).transpose(1, 0, 2, 3)
    verts = np.einsum("tvab,tvb->tva", blend[..., :3], v_posed) + blend[..., 3]
    return verts, G[..., :3, 3].copy()


def pose_to_rotmats(pose: np.ndarray) -> np.ndarray:
    """(T, 72) axis-angle → (T, 24, 3, 3)."""
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], -1, 3))
