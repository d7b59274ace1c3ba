"""Pose metrics in numpy: metres in, millimetres out, and the official evaluation.

The per-array functions take joints/vertices as given (no alignment) of shape
(..., K, 3); leading axes are frames, flattened in order. `evaluate_poses` is the
official protocol of `jingyi-zhang/LiDARCap metric.py output_metric`
(lidarcap.md §5):

1. poses cast to float32; 2. joints and vertices of SMPL(pose, beta = 0) without
translation, the joints regressed from the posed vertices (J_regressor, as the
official `get_full_joints`); 3. joints root-aligned (minus joint 0), pred and GT;
4. MPJPE, PA-MPJPE (per-frame similarity Procrustes), PVE on the unaligned
vertices, PCK@0.3/0.5 of the torso length 0.5127067 m, acceleration error over
all frames concatenated (mm/frame^2, no division by dt^2).

Procrustes runs in float64 here (the official code uses float32 torch): the
difference is far below 0.01 mm.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from common.errors import InputError

TORSO_LENGTH = 0.5127067   # m, `torsal_length` of the official metric.py
M_TO_MM = 1000.0
# Distance bins (m) for the breakdown: the paper's six 3 m columns (11-13, ..., 26-28 m),
# as half-open intervals, with the ends open so that every frame lands in one.
DISTANCE_EDGES = (0.0, 14.0, 17.0, 20.0, 23.0, 26.0, math.inf)


def _frames(a, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise InputError(f"{name}: expected points of shape (..., K, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: contains NaN or inf")
    return arr.reshape(-1, arr.shape[-2], 3)


def _pair(pred, gt, what: str = "joints") -> tuple[np.ndarray, np.ndarray]:
    p, g = _frames(pred, f"pred {what}"), _frames(gt, f"gt {what}")
    if p.shape != g.shape:
        raise InputError(f"pred {what} {p.shape} and gt {what} {g.shape}: shapes differ")
    if len(p) == 0:
        raise InputError(f"{what}: no frames")
    return p, g


def root_align(joints, root: int = 0) -> np.ndarray:
    """Joints (..., K, 3) minus their joint `root`."""
    j = np.asarray(joints, dtype=np.float64)
    return j - j[..., root:root + 1, :]


def per_frame_error(pred, gt) -> np.ndarray:
    """(F,) mean point-to-point distance per frame, metres."""
    p, g = _pair(pred, gt)
    return np.linalg.norm(p - g, axis=-1).mean(-1)


def mpjpe(pred, gt) -> float:
    """Mean per-joint position error, mm."""
    return float(per_frame_error(pred, gt).mean() * M_TO_MM)


def procrustes_align(pred, gt) -> np.ndarray:
    """pred (F, K, 3) mapped onto gt per frame by the best similarity s R x + t (det R = +1)."""
    p, g = _pair(pred, gt)
    mu_p, mu_g = p.mean(1, keepdims=True), g.mean(1, keepdims=True)
    xp, xg = p - mu_p, g - mu_g
    var = (xp ** 2).sum((1, 2))
    k = np.einsum("fki,fkj->fij", xp, xg)   # sum_k xp_k xg_k^T
    u, _, vt = np.linalg.svd(k)
    v = np.swapaxes(vt, 1, 2)
    z = np.tile(np.eye(3), (len(p), 1, 1))
    # A reflection would fit better for some frames; flip the weakest axis instead.
    z[:, 2, 2] = np.sign(np.linalg.det(u @ vt))
    r = v @ z @ np.swapaxes(u, 1, 2)
    scale = np.trace(r @ k, axis1=1, axis2=2) / np.where(var > 0, var, 1.0)
    t = mu_g - scale[:, None, None] * (mu_p @ np.swapaxes(r, 1, 2))
    return scale[:, None, None] * (p @ np.swapaxes(r, 1, 2)) + t


def pa_mpjpe(pred, gt) -> float:
    """MPJPE after per-frame similarity Procrustes alignment, mm."""
    return mpjpe(procrustes_align(pred, gt), gt)


def pck(pred, gt, thr: float) -> float:
    """Share of (frame, joint) pairs closer than thr x 0.5127067 m (0.3 -> 153.8 mm)."""
    p, g = _pair(pred, gt)
    return float((np.linalg.norm(p - g, axis=-1) < thr * TORSO_LENGTH).mean())


def per_frame_accel_error(pred, gt) -> np.ndarray:
    """(F - 2,) mean over joints of |(x[t-1] - 2x[t] + x[t+1])_pred - (...)_gt|, metres,
    for the middle frames t = 1 .. F-2."""
    p, g = _pair(pred, gt)
    if len(p) < 3:
        raise InputError(f"accel_error: needs at least 3 frames, got {len(p)}")
    acc = lambda x: x[:-2] - 2 * x[1:-1] + x[2:]  # noqa: E731
    return np.linalg.norm(acc(p) - acc(g), axis=-1).mean(-1)


def accel_error(pred, gt) -> float:
    """Acceleration error over the frames in order (concatenated), mm/frame^2."""
    return float(per_frame_accel_error(pred, gt).mean() * M_TO_MM)


def pve(pred_verts, gt_verts) -> float:
    """Mean per-vertex error without alignment, mm."""
    p, g = _pair(pred_verts, gt_verts, "vertices")
    return float(np.linalg.norm(p - g, axis=-1).mean() * M_TO_MM)


def _summary(pj: np.ndarray, gj: np.ndarray, vert_err: np.ndarray, accel: np.ndarray) -> dict:
    """Metrics of frames whose joints, per-frame PVE (m) and per-frame accel (m, NaN if
    the frame has no neighbours) are given."""
    err = np.linalg.norm(pj - gj, axis=-1)
    pa = np.linalg.norm(procrustes_align(pj, gj) - gj, axis=-1)
    acc = accel[np.isfinite(accel)]
    return {
        "n_frames": int(len(pj)),
        "mpjpe": float(err.mean() * M_TO_MM),
        "pa_mpjpe": float(pa.mean() * M_TO_MM),
        "pve": float(vert_err.mean() * M_TO_MM),
        "pck_0.3": float((err < 0.3 * TORSO_LENGTH).mean()),
        "pck_0.5": float((err < 0.5 * TORSO_LENGTH).mean()),
        "accel": float(acc.mean() * M_TO_MM) if len(acc) else None,
    }


def _bin_label(lo: float, hi: float) -> str:
    if lo <= 0 and math.isinf(hi):
        return "all"
    if lo <= 0:
        return f"<{hi:g} m"
    if math.isinf(hi):
        return f">={lo:g} m"
    return f"{lo:g}-{hi:g} m"


def evaluate_poses(pred_pose, gt_pose, body, distances=None,
                   bins: Sequence[float] = DISTANCE_EDGES, joints: str = "regressed",
                   chunk: int = 1024) -> dict:
    """The official LiDARCap evaluation of axis-angle poses (F, 72) in frame order.

    `body` is a numpy body (`motions.body.load_body_model(...)`). With `distances`
    (F,) in metres, the result also has ``bins``: one summary per half-open interval
    [edge_i, edge_i+1) (the acceleration of frame t, from frames t-1..t+1, counts in
    the bin of t). Returns mm (PCK as a share): mpjpe, pa_mpjpe, pve, pck_0.3,
    pck_0.5, accel, n_frames. `joints="skeleton"` uses the body's posed skeleton joints
    instead of the official J_regressor @ vertices (for data whose labels are those).
    """
    pred = np.asarray(pred_pose)
    gt = np.asarray(gt_pose)
    if pred.ndim < 1 or pred.shape[-1] != 72 or gt.ndim < 1 or gt.shape[-1] != 72:
        raise InputError(f"evaluate_poses: expected poses of shape (F, 72), got pred {pred.shape}, gt {gt.shape}")
    # The official evaluation casts both to float32 before running SMPL.
    pred = pred.reshape(-1, 72).astype(np.float32)
    gt = gt.reshape(-1, 72).astype(np.float32)
    if pred.shape != gt.shape:
        raise InputError(f"evaluate_poses: pred poses {pred.shape} and gt poses {gt.shape} differ in length")
    if len(pred) < 3:
        raise InputError(f"evaluate_poses: needs at least 3 frames, got {len(pred)}")
    for name, arr in (("pred pose", pred), ("gt pose", gt)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"evaluate_poses: {name} contains NaN or inf")
    if joints not in ("regressed", "skeleton"):
        raise InputError(f"evaluate_poses: joints must be 'regressed' or 'skeleton', got {joints!r}")
    regressor = np.asarray(body.data.J_regressor, dtype=np.float64)
    n = len(pred)
    pj = np.empty((n, regressor.shape[0], 3))
    gj = np.empty_like(pj)
    vert_err = np.empty(n)
    # In chunks: a whole test set of vertices would not fit in memory.
    for s in range(0, n, chunk):
        po, go = body.forward(pred[s:s + chunk]), body.forward(gt[s:s + chunk])
        vert_err[s:s + chunk] = np.linalg.norm(po.vertices - go.vertices, axis=-1).mean(-1)
        if joints == "regressed":
            pj[s:s + chunk] = np.einsum("jv,fvc->fjc", regressor, po.vertices)
            gj[s:s + chunk] = np.einsum("jv,fvc->fjc", regressor, go.vertices)
        else:
            pj[s:s + chunk], gj[s:s + chunk] = po.joints, go.joints
    pj, gj = root_align(pj), root_align(gj)
    accel = np.full(n, np.nan)
    accel[1:-1] = per_frame_accel_error(pj, gj)
    result = _summary(pj, gj, vert_err, accel)
    if distances is not None:
        d = np.asarray(distances, dtype=np.float64).reshape(-1)
        if d.shape != (n,) or not np.all(np.isfinite(d)):
            raise InputError(f"evaluate_poses: distances must be {n} finite values (one per frame), "
                             f"got shape {d.shape}")
        edges = [float(e) for e in bins]
        if len(edges) < 2 or any(b <= a for a, b in zip(edges[:-1], edges[1:])):
            raise InputError(f"evaluate_poses: bins must be increasing edges, got {list(bins)}")
        result["bins"] = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = (d >= lo) & (d < hi)
            # None for an open end keeps the JSON standard (no Infinity).
            row = {"label": _bin_label(lo, hi), "lo": lo, "hi": None if math.isinf(hi) else hi}
            if sel.any():
                row.update(_summary(pj[sel], gj[sel], vert_err[sel], accel[sel]))
            else:
                row.update({"n_frames": 0})
            result["bins"].append(row)
    return result
