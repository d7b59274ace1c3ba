"""train.metrics against plain loops, hand-worked cases and a loop-based SMPL."""

import json
import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.body import load_body_model
from tests.fixtures.smpl_files import reference_lbs, stick_model
from train.metrics import accel_error, evaluate_poses, mpjpe, pa_mpjpe, pck, procrustes_align, pve, root_align


def _joints(n=10, seed=0):
    return np.random.default_rng(seed).normal(0, 0.4, (n, 24, 3))


def _loop_mpjpe(p, g):
    total = 0.0
    for f in range(len(p)):
        total += sum(math.dist(p[f, j], g[f, j]) for j in range(p.shape[1])) / p.shape[1]
    return 1000 * total / len(p)


def test_mpjpe_matches_loop_and_constant_offset():
    p, g = _joints(seed=1), _joints(seed=2)
    assert mpjpe(p, g) == pytest.approx(_loop_mpjpe(p, g), rel=1e-12)
    offset = np.array([0.3, -0.4, 0.0])   # 0.5 m
    assert mpjpe(g + offset, g) == pytest.approx(500.0)
    assert mpjpe(root_align(g + offset), root_align(g)) == pytest.approx(0.0, abs=1e-9)


def test_pa_mpjpe_of_a_similar_copy_is_zero():
    g = _joints(seed=3)
    rot = Rotation.from_rotvec(np.random.default_rng(4).normal(0, 1, (10, 3))).as_matrix()
    scale = np.linspace(0.5, 2.0, 10)
    p = scale[:, None, None] * np.einsum("fij,fkj->fki", rot, g) + np.array([1.0, -2.0, 3.0])
    assert mpjpe(p, g) > 100
    assert pa_mpjpe(p, g) == pytest.approx(0.0, abs=1e-9)


def test_procrustes_keeps_det_plus_one_for_a_mirror_image():
    g = _joints(1, seed=5)
    mirrored = g * np.array([-1.0, 1.0, 1.0])
    # Allowing reflections would give 0; the official det fix must not.
    assert pa_mpjpe(mirrored, g) > 10


def test_procrustes_matches_numerical_optimum():
    rng = np.random.default_rng(6)
    g = _joints(3, seed=7)
    p = g + rng.normal(0, 0.05, g.shape)
    p = 1.3 * p @ Rotation.from_rotvec([0.2, 0.5, -0.1]).as_matrix().T + 0.4
    got = procrustes_align(p, g)
    for f in range(3):
        def cost(x):
            a = np.exp(x[0]) * p[f] @ Rotation.from_rotvec(x[1:4]).as_matrix().T + x[4:]
            return ((a - g[f]) ** 2).sum()
        best = minimize(cost, np.zeros(7), method="BFGS", options={"gtol": 1e-12}).fun
        assert ((got[f] - g[f]) ** 2).sum() == pytest.approx(best, rel=1e-6)


def test_pck_thresholds_153_8_and_256_4_mm():
    g = np.zeros((1, 4, 3))
    p = g.copy()
    p[0, :, 0] = [0.1537, 0.1539, 0.2563, 0.2565]
    assert pck(p, g, 0.3) == pytest.approx(1 / 4)
    assert pck(p, g, 0.5) == pytest.approx(3 / 4)


def test_accel_error_constant_velocity_is_zero_and_quadratic_by_hand():
    g = _joints(12, seed=8)
    t = np.arange(12)[:, None, None]
    v = np.random.default_rng(9).normal(0, 0.01, (1, 24, 3))
    assert accel_error(g + t * v, g) == pytest.approx(0.0, abs=1e-9)
    # x(t) = a t^2 has second difference 2a at every frame.
    a = np.array([0.003, 0.0, -0.004])   # |2a| = 10 mm
    assert accel_error(g + t ** 2 * a, g) == pytest.approx(10.0)
    p = g + np.random.default_rng(10).normal(0, 0.02, g.shape)
    ref = np.mean([np.mean([np.linalg.norm((p[f - 1, j] - 2 * p[f, j] + p[f + 1, j])
                                           - (g[f - 1, j] - 2 * g[f, j] + g[f + 1, j]))
                            for j in range(24)]) for f in range(1, 11)]) * 1000
    assert accel_error(p, g) == pytest.approx(ref)


def test_pve_matches_loop_and_bad_input():
    p, g = _joints(seed=11), _joints(seed=12)
    assert pve(p, g) == pytest.approx(_loop_mpjpe(p, g))
    with pytest.raises(InputError, match="shapes differ"):
        mpjpe(p[:, :10], g)
    bad = p.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        pa_mpjpe(bad, g)


@pytest.fixture(scope="module")
def stick(tmp_path_factory):
    arrays = stick_model(seed=0, per_bone=3, pose_correctives=True)
    path = tmp_path_factory.mktemp("stick") / "stick.npz"
    np.savez(path, **arrays)
    return arrays, load_body_model(path)


# `torsal_length` of the official LiDARCap metric.py: PCK@0.3 = 153.8 mm, PCK@0.5 = 256.4 mm.
OFFICIAL_TORSO_M = 0.5127067


def _loop_pa_errors(p, g):
    """Per-joint distances (m) after each frame's best similarity, by Kabsch (scipy's
    proper-rotation `align_vectors`) and the least-squares scale, one frame at a time."""
    out = np.empty(p.shape[:2])
    for f in range(len(p)):
        pc, gc = p[f] - p[f].mean(0), g[f] - g[f].mean(0)
        rot, _ = Rotation.align_vectors(gc, pc)
        turned = rot.apply(pc)
        scale = sum(float(np.dot(gc[k], turned[k])) for k in range(len(pc))) / float((pc ** 2).sum())
        for k in range(p.shape[1]):
            out[f, k] = math.dist(scale * turned[k] + g[f].mean(0), g[f, k])
    return out


def loop_summary(pj, gj, pv, gv, frames=None):
    """Every field of an evaluate_poses summary by plain loops over frames and joints, for
    the frames `frames` (default all); accel of frame t uses t-1, t, t+1 of the whole
    sequence, and counts for frames t in `frames` that have both neighbours."""
    n = len(pj)
    frames = list(range(n)) if frames is None else list(frames)
    dists = [math.dist(pj[f, j], gj[f, j]) for f in frames for j in range(pj.shape[1])]
    pa = _loop_pa_errors(pj[frames], gj[frames])
    # Python lists: math.dist over numpy rows would spend seconds on a 13k-vertex body.
    pve_frames = [sum(map(math.dist, pv[f].tolist(), gv[f].tolist())) / pv.shape[1] for f in frames]
    acc = []
    for f in frames:
        if 0 < f < n - 1:
            acc.append(np.mean([np.linalg.norm((pj[f - 1, j] - 2 * pj[f, j] + pj[f + 1, j])
                                               - (gj[f - 1, j] - 2 * gj[f, j] + gj[f + 1, j]))
                                for j in range(pj.shape[1])]))
    return {
        "n_frames": len(frames),
        "mpjpe": 1000 * np.mean(dists),
        "pa_mpjpe": 1000 * pa.mean(),
        "pve": 1000 * np.mean(pve_frames),
        "pck_0.3": sum(d < 0.3 * OFFICIAL_TORSO_M for d in dists) / len(dists),
        "pck_0.5": sum(d < 0.5 * OFFICIAL_TORSO_M for d in dists) / len(dists),
        "accel": 1000 * np.mean(acc) if acc else None,
    }


def _assert_summary(got: dict, want: dict) -> None:
    assert set(got) >= set(want)
    for key, value in want.items():
        if value is None or key == "n_frames":
            assert got[key] == value, key
        else:
            assert got[key] == pytest.approx(value, rel=1e-6, abs=1e-9), key


def _reference_eval(arrays, pred_pose, gt_pose):
    """The official protocol by hand: float32 poses, loop SMPL at beta = 0, regressed joints
    (root-aligned) and vertices (as posed)."""
    reg = arrays["J_regressor"]
    pj, gj, pv, gv = [], [], [], []
    for pp, gp in zip(pred_pose.astype(np.float32).astype(np.float64), gt_pose.astype(np.float32).astype(np.float64)):
        v1, _ = reference_lbs(arrays, pp, np.zeros(10))
        v2, _ = reference_lbs(arrays, gp, np.zeros(10))
        pv.append(v1)
        gv.append(v2)
        pj.append(reg @ v1 - (reg @ v1)[0])
        gj.append(reg @ v2 - (reg @ v2)[0])
    return tuple(map(np.array, (pj, gj, pv, gv)))


def test_evaluate_poses_follows_the_official_protocol(stick):
    arrays, body = stick
    rng = np.random.default_rng(13)
    gt = rng.normal(0, 0.3, (9, 72))
    pred = gt + rng.normal(0, 0.1, gt.shape)
    res = evaluate_poses(pred, gt, body, chunk=4)
    pj, gj, pv, gv = _reference_eval(arrays, pred, gt)
    want = loop_summary(pj, gj, pv, gv)
    # The two PCK thresholds must see different errors, or swapping them would go unnoticed.
    assert 0.5 < want["pck_0.3"] < want["pck_0.5"] - 0.05
    assert want["n_frames"] == 9
    _assert_summary(res, want)
    # Joints are regressed from the posed vertices, not the skeleton's joints.
    skel_p = root_align(body.forward(pred.astype(np.float32)).joints)
    skel_g = root_align(body.forward(gt.astype(np.float32)).joints)
    assert abs(mpjpe(skel_p, skel_g) - res["mpjpe"]) > 1e-3
    skel = evaluate_poses(pred, gt, body, joints="skeleton")
    assert skel["mpjpe"] == pytest.approx(mpjpe(skel_p, skel_g), rel=1e-9)
    assert skel["pve"] == res["pve"]
    assert "bins" not in res


def test_evaluate_poses_casts_to_float32(stick):
    _, body = stick
    gt = np.random.default_rng(14).normal(0, 0.3, (4, 72)).astype(np.float32).astype(np.float64)
    res = evaluate_poses(gt + 1e-12, gt, body)
    assert res["mpjpe"] == 0.0 and res["pve"] == 0.0 and res["accel"] == 0.0


def test_evaluate_poses_distance_bins(stick):
    arrays, body = stick
    rng = np.random.default_rng(15)
    gt = rng.normal(0, 0.3, (12, 72))
    pred = gt + rng.normal(0, 0.1, gt.shape)
    dist = np.array([12.0, 13.9, 14.0, 15, 16, 18, 18, 19, 21, 24, 27, 30])
    res = evaluate_poses(pred, gt, body, distances=dist)
    labels = [b["label"] for b in res["bins"]]
    assert labels == ["<14 m", "14-17 m", "17-20 m", "20-23 m", "23-26 m", ">=26 m"]
    assert [b["n_frames"] for b in res["bins"]] == [2, 3, 3, 1, 1, 2]
    json.dumps(res, allow_nan=False)
    # Every field of every bin is that of the bin's frames; accel of frame t uses t-1 and t+1.
    pj, gj, pv, gv = _reference_eval(arrays, pred, gt)
    _assert_summary(res, loop_summary(pj, gj, pv, gv))
    edges = [0, 14, 17, 20, 23, 26, math.inf]
    for b, lo, hi in zip(res["bins"], edges[:-1], edges[1:]):
        frames = [f for f in range(12) if lo <= dist[f] < hi]
        _assert_summary(b, loop_summary(pj, gj, pv, gv, frames))
    empty = evaluate_poses(pred, gt, body, distances=dist, bins=(40, 50))
    assert empty["bins"][0]["n_frames"] == 0


def test_evaluate_poses_bad_input(stick):
    _, body = stick
    gt = np.zeros((5, 72))
    with pytest.raises(InputError, match="differ in length"):
        evaluate_poses(gt[:4], gt, body)
    with pytest.raises(InputError, match=r"\(F, 72\)"):
        evaluate_poses(gt[:, :69], gt[:, :69], body)
    bad = gt.copy()
    bad[2, 5] = np.inf
    with pytest.raises(InputError, match="NaN or inf"):
        evaluate_poses(bad, gt, body)
    with pytest.raises(InputError, match="distances"):
        evaluate_poses(gt, gt, body, distances=np.ones(4))
    with pytest.raises(InputError, match="increasing"):
        evaluate_poses(gt, gt, body, distances=np.ones(5), bins=(10, 5))
