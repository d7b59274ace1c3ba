"""Small SMPL-format models for tests, written in the exact official file formats.

`stick_model()` is a 24-joint stick figure in SMPL's T-pose conventions (Y up,
facing +Z, +X = subject's left): vertices lie along the bones, so posing it has an
outcome one can check by hand. `write_official_pkl` writes it the way the SMPL 1.0
release does: a Python-2-protocol pickle whose arrays are chumpy `Ch` objects and
whose `J_regressor` is a scipy.sparse CSC matrix, without chumpy installed.
"""

from __future__ import annotations

import pickle
import sys
import types

import numpy as np
import scipy.sparse

PARENTS = np.array([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21])
REST_JOINTS = np.array([
    [0.0, 0.93, 0.0], [0.09, 0.85, 0.0], [-0.09, 0.85, 0.0], [0.0, 1.03, 0.0],
    [0.10, 0.48, 0.0], [-0.10, 0.48, 0.0], [0.0, 1.16, 0.0], [0.10, 0.08, 0.0],
    [-0.10, 0.08, 0.0], [0.0, 1.22, 0.0], [0.10, 0.02, 0.12], [-0.10, 0.02, 0.12],
    [0.0, 1.45, 0.0], [0.08, 1.38, 0.0], [-0.08, 1.38, 0.0], [0.0, 1.58, 0.0],
    [0.18, 1.40, 0.0], [-0.18, 1.40, 0.0], [0.45, 1.40, 0.0], [-0.45, 1.40, 0.0],
    [0.70, 1.40, 0.0], [-0.70, 1.40, 0.0], [0.78, 1.40, 0.0], [-0.78, 1.40, 0.0],
])


def stick_model(seed: int = 0, per_bone: int = 6, pose_correctives: bool = True) -> dict[str, np.ndarray]:
    """Arrays of an SMPL-format stick figure, keyed as in the official files."""
    rng = np.random.default_rng(seed)
    verts, owner = [], []
    children = {j: [c for c in range(24) if PARENTS[c] == j] for j in range(24)}
    for j in range(24):
        ends = [REST_JOINTS[c] for c in children[j]] or [REST_JOINTS[j] + np.array([0.0, 0.08, 0.0])]
        for end in ends:
            for t in np.linspace(0.1, 0.9, per_bone):
                verts.append(REST_JOINTS[j] + t * (end - REST_JOINTS[j]) + rng.normal(0, 0.01, 3))
                owner.append(j)
        # A vertex on each joint centre lets the regressor pick the joint exactly.
        verts.append(REST_JOINTS[j].copy())
        owner.append(j)
    v = np.array(verts)
    owner = np.array(owner)
    V = len(v)
    weights = np.zeros((V, 24))
    weights[np.arange(V), owner] = 1.0
    # Blend the first vertices of each bone with the parent, as real skinning does near joints.
    blend = rng.uniform(0.0, 0.3, V) * (PARENTS[owner] >= 0)
    weights[np.arange(V), owner] -= blend
    weights[np.arange(V), np.maximum(PARENTS[owner], 0)] += blend
    centre_idx = [int(np.flatnonzero(owner == j)[-1]) for j in range(24)]
    J_regressor = np.zeros((24, V))
    J_regressor[np.arange(24), centre_idx] = 1.0
    shapedirs = rng.normal(0, 0.003, (V, 3, 10))
    shapedirs[:, :, 0] = 0.0
    shapedirs[:, 1, 0] = 0.05 * v[:, 1]  # β₀ scales height
    posedirs = rng.normal(0, 1e-3, (V, 3, 207)) if pose_correctives else np.zeros((V, 3, 207))
    faces = np.stack([np.arange(V - 2), np.arange(1, V - 1), np.arange(2, V)], axis=1).astype(np.uint32)
    kintree = np.stack([np.where(PARENTS < 0, 4294967295, PARENTS), np.arange(24)]).astype(np.int64)
    return dict(v_template=v, shapedirs=shapedirs, posedirs=posedirs, J_regressor=J_regressor,
                weights=weights, kintree_table=kintree, f=faces)


def write_official_pkl(path, arrays: dict[str, np.ndarray], j_regressor=None) -> None:
    """Pickle like SMPL 1.0: chumpy-wrapped arrays, sparse J_regressor, protocol 2.

    `j_regressor` replaces the sparse matrix built from the arrays (a test may hand in
    one whose shape or indices it has tampered with)."""
    chumpy = types.ModuleType("chumpy")
    chumpy_ch = types.ModuleType("chumpy.ch")

    class Ch:  # mimics chumpy.ch.Ch's pickled state: the array lives under 'x'
        def __init__(self, x):
            self.x = x

        def __getstate__(self):
            return {"x": self.x, "_dirty_vars": set(), "_itr": None}

    Ch.__module__ = "chumpy.ch"
    Ch.__qualname__ = "Ch"
    chumpy_ch.Ch = Ch
    chumpy.ch = chumpy_ch
    payload = dict(arrays)
    payload["shapedirs"] = Ch(arrays["shapedirs"])
    payload["v_template"] = Ch(arrays["v_template"])
    payload["J_regressor"] = (scipy.sparse.csc_matrix(arrays["J_regressor"]) if j_regressor is None
                              else j_regressor)
    payload["J_regressor_prior"] = scipy.sparse.csc_matrix(arrays["J_regressor"])
    payload["bs_style"] = "lbs"
    payload["bs_type"] = "lrotmin"
    payload["J"] = arrays["J_regressor"] @ arrays["v_template"]
    saved = {k: sys.modules.get(k) for k in ("chumpy", "chumpy.ch")}
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = chumpy, chumpy_ch
    try:
        with open(path, "wb") as fh:
            pickle.dump(payload, fh, protocol=2)
    finally:
        for k, mod in saved.items():
            if mod is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = mod


def reference_lbs(arrays: dict[str, np.ndarray], pose: np.ndarray, betas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The SMPL equations written out plainly, one frame, loops instead of batching."""
    v = arrays["v_template"] + np.tensordot(arrays["shapedirs"][:, :, : len(betas)], betas, axes=([2], [0]))
    J = arrays["J_regressor"] @ v
    R = []
    for j in range(24):
        th = pose[3 * j: 3 * j + 3]
        a = np.linalg.norm(th + 1e-8)
        k = th / a
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R.append(np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K)
    feat = np.concatenate([(R[j] - np.eye(3)).ravel() for j in range(1, 24)])
    v = v + np.tensordot(arrays["posedirs"], feat, axes=([2], [0]))
    G = [None] * 24
    for j in range(24):
        M = np.eye(4)
        M[:3, :3] = R[j]
        M[:3, 3] = J[j] if j == 0 else J[j] - J[PARENTS[j]]
        G[j] = M if j == 0 else G[PARENTS[j]] @ M
    out = np.zeros_like(v)
    for i in range(len(v)):
        Tv = np.zeros((4, 4))
        for j in range(24):
            A = G[j].copy()
            A[:3, 3] -= G[j][:3, :3] @ J[j]
            Tv += arrays["weights"][i, j] * A
        out[i] = (Tv @ np.append(v[i], 1.0))[:3]
    return out, np.array([g[:3, 3] for g in G])
