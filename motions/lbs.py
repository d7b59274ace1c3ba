"""SMPL linear blend skinning in numpy (formats.md §8), batched over frames.

Kept as plain functions on arrays; `motions.body_torch` is the differentiable twin
and the tests hold the two to 1e-5.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.sparse

from motions.rotations import axis_angle_to_matrix

XYZ = (0, 1, 2)
HEIGHT = (1,)  # SMPL's vertical coordinate: all that grounding and foot contact need
_SPARSE_BELOW = 0.25  # weights denser than this are multiplied as dense arrays


def shaped_template(v_template: np.ndarray, shapedirs: np.ndarray, betas: np.ndarray) -> np.ndarray:
    """V_shaped = T̄ + Σ β_l S_l for betas (..., B) → (..., V, 3)."""
    B = betas.shape[-1]
    V = v_template.shape[0]
    shaped = betas.reshape(-1, B) @ shapedirs[:, :, :B].reshape(V * 3, B).T
    shaped += v_template.reshape(-1)  # in place: for many shapes this is the largest array here
    return shaped.reshape(betas.shape[:-1] + (V, 3))


_CACHE: dict = {}


def _memo(sources: tuple, extra, make: Callable):
    """make(), memoised on the identity of the `sources` arrays (and `extra`): a clip poses
    one shape frame after frame, and these products cost more than the posing itself."""
    key = tuple(map(id, sources)) + (extra,)
    hit = _CACHE.get(key)
    # The entry keeps its sources alive and is checked by identity, so a reused id()
    # can never return another model's product.
    if hit is None or any(a is not b for a, b in zip(hit[0], sources)):
        if len(_CACHE) >= 32:
            _CACHE.clear()
        hit = _CACHE[key] = (sources, make())
    return hit[1]


def _rest_for_betas(v_template, shapedirs, J_regressor, betas):
    """Shaped template and rest joints for one shape, memoised."""
    def make():
        shaped = shaped_template(v_template, shapedirs, betas)
        return shaped, J_regressor @ shaped
    return _memo((v_template, shapedirs, J_regressor), ("rest", betas.tobytes()), make)


def _as_product_matrix(m: np.ndarray):
    """Most vertices follow one or two joints: a sparse matrix then does a fraction of the work."""
    return scipy.sparse.csr_matrix(m) if np.count_nonzero(m) < _SPARSE_BELOW * m.size else m


def _rows(m, vertex_ids):
    return m if vertex_ids is None else m[vertex_ids]


def blend_matrix(weights: np.ndarray, points: np.ndarray):
    """Q (V, 4J) with Q[v, 4j + k] = w_vj [p_v; 1]_k (sparse when most weights are zero).

    With the points fixed, frame t's skinned coordinates are Q @ A_t, A_t[4j + k, r] =
    A[t, j, r, k]: the weighted sum and the affine map in one product.
    """
    V, J = weights.shape
    hom = np.concatenate([points, np.ones((V, 1))], axis=1)
    return _as_product_matrix((weights[:, :, None] * hom[:, None, :]).reshape(V, J * 4))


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


def skinning_transforms(G: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """A_j = G_j · [I | −J_j] (T, J, 3, 4): each joint's motion relative to the rest pose."""
    A = G[..., :3, :].copy()
    A[..., :, 3] -= np.einsum("tjab,tjb->tja", G[..., :3, :3], rest_joints)
    return A


def lbs(v_template: np.ndarray, shapedirs: np.ndarray, posedirs: np.ndarray | None,
        J_regressor: np.ndarray, weights: np.ndarray, parents: np.ndarray,
        rotmats: np.ndarray, betas: np.ndarray, coords: tuple[int, ...] = XYZ,
        vertex_ids: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pose and shape the body.

    rotmats (T, J, 3, 3); betas (T, B) or (B,) shared by all frames; posedirs may be
    None when the model has no pose correctives. `coords` picks the vertex coordinates
    to compute (`HEIGHT` = y only, a third of the blending) and `vertex_ids` the
    vertices (default all). Returns vertices (T, V', len(coords)), which may be a
    strided view, and the posed skeleton joints (T, J, 3), before any translation.
    """
    T, J = rotmats.shape[:2]
    ids = slice(None) if vertex_ids is None else np.asarray(vertex_ids)
    if betas.ndim == 1:
        shaped, rest = _rest_for_betas(v_template, shapedirs, J_regressor, betas)
        rest_joints = np.broadcast_to(rest, (T, J, 3))
        v_shaped = shaped[ids]
    else:
        v_shaped = shaped_template(v_template[ids], shapedirs[ids], betas)
        # Linear in β, so the template and the shape directions are regressed once per model.
        B = betas.shape[-1]
        rest0, dirs = _memo((v_template, shapedirs, J_regressor), ("joint dirs", B), lambda: (
            J_regressor @ v_template,
            np.einsum("jv,vcb->jcb", J_regressor, shapedirs[:, :, :B]).reshape(J * 3, B).T))
        rest_joints = rest0 + (betas @ dirs).reshape(T, J, 3)
    G = chain_transforms(rotmats, np.ascontiguousarray(rest_joints), parents)
    A = skinning_transforms(G, rest_joints)
    if tuple(coords) != XYZ:
        A = A[:, :, list(coords)]
    R = A.shape[2]
    if posedirs is None and betas.ndim == 1:
        # The same rest points in every frame: fold them into the weights (memoised per
        # shape), and each frame's skinning is one product.
        Q = _rows(_memo((weights, shaped), "blend", lambda: blend_matrix(weights, shaped)), vertex_ids)
        if R == 1:
            # One product for all frames; its vertex-major result is returned as a view
            # (a transposing copy would cost more than the product).
            verts = (Q @ A[:, :, 0].reshape(T, J * 4).T).T[..., None]
        else:
            # Frame by frame the result lands in (T, V', R) order without a transpose.
            verts = np.empty((T, Q.shape[0], R))
            A_t = A.transpose(0, 1, 3, 2).reshape(T, J * 4, R)
            for t in range(T):
                verts[t] = Q @ A_t[t]
    else:
        if posedirs is not None:
            feat = (rotmats[:, 1:] - np.eye(3)).reshape(T, -1)
            pd = posedirs[ids]
            v_posed = (feat @ pd.reshape(-1, pd.shape[-1]).T).reshape(T, -1, 3)
            v_posed += v_shaped
        else:
            v_posed = v_shaped
        W = _rows(_memo((weights,), "weights", lambda: _as_product_matrix(weights)), vertex_ids)
        verts = np.empty((T, W.shape[0], R))
        A_t = A.reshape(T, J, R * 4)
        # Frame by frame, the per-vertex transforms (V', R, 4) stay in cache for the affine map.
        for t in range(T):
            blend = (W @ A_t[t]).reshape(-1, R, 4)
            np.einsum("vrk,vk->vr", blend[..., :3], v_posed[t], out=verts[t])
            verts[t] += blend[..., 3]
    return verts, G[..., :3, 3].copy()


def pose_to_rotmats(pose: np.ndarray) -> np.ndarray:
    """(T, 72) axis-angle → (T, 24, 3, 3)."""
    return axis_angle_to_matrix(pose.reshape(pose.shape[0], -1, 3))
