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


_REST_CACHE: dict = {}


def _rest_for_betas(v_template, shapedirs, J_regressor, betas):
    """Shaped template and rest joints for one shape, memoised: a clip poses one shape
    frame after frame, and these products cost more than the posing itself."""
    key = (id(v_template), id(shapedirs), id(J_regressor), betas.tobytes())
    hit = _REST_CACHE.get(key)
    # The entry keeps its source arrays alive and is checked by identity, so a reused id()
    # can never return another model's template.
    if hit is None or hit[0] is not v_template or hit[1] is not shapedirs or hit[2] is not J_regressor:
        shaped = shaped_template(v_template, shapedirs, betas)
        hit = (v_template, shapedirs, J_regressor, shaped, J_regressor @ shaped)
        if len(_REST_CACHE) > 16:
            _REST_CACHE.clear()
        _REST_CACHE[key] = hit
    return hit[3], hit[4]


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
        shaped, rest = _rest_for_betas(v_template, shapedirs, J_regressor, betas)
        v_shaped = np.broadcast_to(shaped, (T, V, 3))
        rest_joints = np.broadcast_to(rest, (T, J, 3))
    else:
        v_shaped = shaped_template(v_template, shapedirs, betas)
        # Linear in β, so regress the template and the shape directions once, not each mesh.
        rest_joints = (J_regressor @ v_template) + (
            betas @ np.einsum("jv,vcb->jcb", J_regressor, shapedirs[:, :, :betas.shape[-1]]).reshape(J * 3, -1).T
        ).reshape(T, J, 3)
    if posedirs is not None:
        feat = (rotmats[:, 1:] - np.eye(3)).reshape(T, -1)
        v_posed = v_shaped + (feat @ posedirs.reshape(V * 3, -1).T).reshape(T, V, 3)
    else:
        v_posed = v_shaped
    G = chain_transforms(rotmats, np.ascontiguousarray(rest_joints), parents)
    # A_j = G_j · [I | −J_j]: skinning transforms relative to the rest pose.
    A = G[..., :3, :].copy()
    A[..., :, 3] -= np.einsum("tjab,tjb->tja", G[..., :3, :3], rest_joints)
    # One GEMM blends the 3×4 transforms of every frame, (T·12, J) @ (J, V); the result is
    # laid out vertex-last so the final affine map is a few contiguous multiply-adds.
    blend = (A.reshape(T, J, 12).transpose(0, 2, 1).reshape(T * 12, J) @ weights.T).reshape(T, 3, 4, V)
    x, y, z = (v_posed[..., c] for c in range(3))
    verts = np.stack([blend[:, r, 0] * x + blend[:, r, 1] * y + blend[:, r, 2] * z + blend[:, r, 3]
                      for r in range(3)], axis=-1)
    return verts, G[..., :3, 3].copy()


def pose_to_rotmats(pose: np.ndarray) -> np.ndarray:
    """(T, 72) axis-angle → (T, 24, 3, 3)."""
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], -1, 3))
