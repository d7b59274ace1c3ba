"""Batched fixed-shape skinning against the plain SMPL equations."""

import platform
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motions.body import load_body_model
from simulate.skinning import FixedShapeSkinner
from tests.fixtures.smpl_files import reference_lbs, stick_model, write_official_pkl


def _body(tmp_path, correctives: bool, weight_error: float = 0.0):
    arrays = stick_model(seed=2, pose_correctives=correctives)
    arrays["weights"] = arrays["weights"] * (1.0 + weight_error)   # rows no longer sum to one
    path = tmp_path / f"stick_{correctives}_{weight_error}.pkl"
    write_official_pkl(path, arrays)
    return load_body_model(path), arrays


@pytest.mark.parametrize("correctives,weight_error", [(False, 0.0), (False, 1e-3), (True, 0.0)])
def test_vertices_match_the_plain_equations(tmp_path, correctives, weight_error):
    body, arrays = _body(tmp_path, correctives, weight_error)
    gen = np.random.default_rng(0)
    pose = gen.normal(0, 0.5, (3, 72))
    betas = gen.normal(0, 1, 10)
    trans = gen.normal(0, 5, (3, 3))
    R = Rotation.random(random_state=3).as_matrix()
    t = np.array([14.0, -2.0, -5.0])
    sk = FixedShapeSkinner(body, betas, dtype=np.float64)
    assert sk.exact == correctives
    v = sk.vertices(pose, trans, R, t)
    assert v.shape == (body.num_vertices, 3, 3)
    for k in range(3):
        ref, _ = reference_lbs(arrays, pose[k], betas)
        np.testing.assert_allclose(v[:, k], (ref + trans[k]) @ R.T + t, atol=1e-9)
    axis = np.array([0.2, -0.3, 0.9]) / np.linalg.norm([0.2, -0.3, 0.9])
    np.testing.assert_allclose(sk.heights(pose, trans, axis, R, t), v @ axis, atol=1e-9)
    # Exact without correctives; with them, blocks of poses round BLAS's products their own way.
    low = float(sk.heights(pose, trans, axis, R, t).min())
    got = sk.lowest(pose, trans, axis, R, t, block=2)
    assert got == low if not correctives else got == pytest.approx(low, rel=0.0, abs=1e-9)


def test_float32_is_close(tmp_path):
    body, arrays = _body(tmp_path, False)
    pose = np.random.default_rng(1).normal(0, 0.5, (2, 72))
    trans = np.array([[20.0, 3.0, -4.0], [21.0, 3.0, -4.0]])
    v = FixedShapeSkinner(body).vertices(pose, trans)
    assert v.dtype == np.float32
    ref, _ = reference_lbs(arrays, pose[1], np.zeros(10))
    np.testing.assert_allclose(v[:, 1], ref + trans[1], atol=2e-5)


def _kernels():
    from simulate import skinning

    if skinning._cast is None:
        return ["none"]
    have = ["baseline"]
    used = skinning._cast.skin_kernel()
    try:
        skinning._cast.skin_kernel("avx2")
        have.append("avx2")
    except ValueError:      # a CPU without AVX2: the baseline loop is all there is
        pass
    skinning._cast.skin_kernel(used)
    return have


@pytest.fixture(params=_kernels())
def skin_kernel(request):
    """Each compiled skinning loop this CPU can run (the AVX2 one is chosen at run time)."""
    from simulate import skinning

    if request.param == "none":
        pytest.skip("simulate._cast is not built (pip install -e .)")
    used = skinning._cast.skin_kernel()
    skinning._cast.skin_kernel(request.param)
    yield request.param
    skinning._cast.skin_kernel(used)


@pytest.mark.parametrize("frames", [16, 5])
def test_compiled_product_gives_scipys_bits_frame_major(frames, skin_kernel):
    """The simulator's batch (16 keyframes) and another width, with the baseline loop and
    the AVX2 one: the same float32 bits as scipy's product, each frame's vertices one
    contiguous block."""
    from simulate import skinning

    assert skinning._cast.skin_kernel() == skin_kernel
    skinner = FixedShapeSkinner(load_body_model("free"), np.linspace(-1.0, 1.0, 10))
    assert skinner.compiled
    gen = np.random.default_rng(3)
    pose, trans = gen.normal(0.0, 0.4, (frames, 72)), gen.normal(0.0, 1.0, (frames, 3))
    R = Rotation.from_rotvec([0.1, -0.3, 1.2]).as_matrix()
    got = skinner.vertices(pose, trans, R, [20.0, -3.0, 5.0])
    skinner.compiled = False
    want = skinner.vertices(pose, trans, R, [20.0, -3.0, 5.0])
    assert got.shape == want.shape == (skinner.num_vertices, frames, 3)
    np.testing.assert_array_equal(got, want)
    assert all(got[:, k].flags.c_contiguous for k in range(frames))
    assert got[:, 2:4].transpose(1, 0, 2).flags.c_contiguous     # a frame's two keyframes, as scanned


def test_given_transforms_are_the_ones_computed_from_the_poses():
    skinner = FixedShapeSkinner(load_body_model("free"))
    gen = np.random.default_rng(4)
    pose, trans = gen.normal(0.0, 0.4, (6, 72)), gen.normal(0.0, 1.0, (6, 3))
    R, t, up = Rotation.from_rotvec([0.0, 0.2, 0.9]).as_matrix(), np.array([12.0, 1.0, -5.0]), np.array([0.0, 0.1, 1.0])
    G = skinner.transforms(pose)
    np.testing.assert_array_equal(skinner.vertices(pose[2:5], trans[2:5], R, t, transforms=G[2:5]),
                                  skinner.vertices(pose[2:5], trans[2:5], R, t))
    np.testing.assert_array_equal(skinner.heights(pose, trans, up, R, t, transforms=G),
                                  skinner.heights(pose, trans, up, R, t))
    with pytest.raises(ValueError, match=r"transforms: expected \(3, 24, 3, 4\)"):
        skinner.vertices(pose[:3], trans[:3], R, t, transforms=G)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_blend_with_residual_holds_the_dense_constructions_entries(dtype):
    """The skinner's Q, built from the nonzero weights, against blend_matrix plus the residual
    column through scipy (the construction it replaced): the same entries in the same order,
    zero products (a coordinate of exactly 0) dropped as a dense-to-sparse conversion drops them."""
    import scipy.sparse

    from motions import lbs
    from simulate.skinning import blend_with_residual

    body = load_body_model("free")
    weights = body.data.weights.copy()
    weights[3] *= 1.0 + 1e-3                        # a row whose weights do not sum to one
    points = body.rest_vertices().copy()
    points[5, 1] = 0.0
    residual = 1.0 - weights.sum(axis=1, keepdims=True)
    ref = scipy.sparse.hstack([lbs.blend_matrix(weights, points), residual], format="csr").astype(dtype)
    got = blend_with_residual(weights, points, dtype)
    assert got.shape == ref.shape and got.dtype == ref.dtype and got.indices.dtype == ref.indices.dtype
    assert np.array_equal(got.indptr, ref.indptr) and np.array_equal(got.indices, ref.indices)
    assert np.array_equal(got.data.view(np.uint8), ref.data.view(np.uint8))


def test_the_skinning_loop_is_picked_at_run_time():
    from simulate import skinning

    if skinning._cast is None:
        pytest.skip("simulate._cast is not built (pip install -e .)")
    flags = open("/proc/cpuinfo").read().split() if Path("/proc/cpuinfo").is_file() else None
    used = skinning._cast.skin_kernel()
    try:
        if flags is not None and platform.machine() == "x86_64":
            assert used == ("avx2" if "avx2" in flags else "baseline")
        with pytest.raises(ValueError, match="expected 'avx2' or 'baseline'"):
            skinning._cast.skin_kernel("avx512")
        assert skinning._cast.skin_kernel("baseline") == "baseline"
    finally:
        skinning._cast.skin_kernel(used)


def _walk(frames: int):
    from motions.library import make_clip

    clip = make_clip("walking", frames / 30.0 + 1.0, 30.0, 0)
    return clip.pose[:frames], clip.trans[:frames]


def test_lowest_is_the_smallest_height_from_a_few_vertices(monkeypatch):
    """lowest() against the whole (V, T) heights: the same float32 value, NaN for a NaN pose,
    with far fewer vertices computed; and the per-vertex bound it prunes with is a lower bound
    of every vertex's heights (checked on all of them)."""
    from simulate import skinning

    skinner = FixedShapeSkinner(load_body_model("free"), np.linspace(-1.0, 1.0, 10))
    pose, trans = _walk(300)
    gen = np.random.default_rng(8)
    pose = pose + gen.normal(0.0, 0.05, pose.shape)
    R, t = Rotation.from_rotvec([0.05, -0.02, 1.3]).as_matrix(), np.array([18.0, -4.0, -6.0])
    counted = []
    real = skinning.FixedShapeSkinner._candidate_rows

    def spy(self, *a):
        rows = real(self, *a)
        counted.append(self.num_vertices if rows is None else len(rows))
        return rows
    monkeypatch.setattr(skinning.FixedShapeSkinner, "_candidate_rows", spy)
    for axis in ([0.0, 0.0, 1.0], [0.03, -0.05, 0.998], [0.0, 0.0, 2.0]):
        axis = np.asarray(axis)
        heights = skinner.heights(pose, trans, axis, R, t)
        assert skinner.lowest(pose, trans, axis, R, t, block=128) == float(heights.min())
        A, shift = skinner._placed(pose, trans, R, t, None)
        w, centres, used, spread, probes, residual = skinner._joint_reach()
        g = np.einsum("c,tjcd,jd->tj", axis, A[:, used][..., :3], centres) + A[:, used][..., 3] @ axis
        bound = w @ g.min(axis=0) - np.linalg.norm(axis) * spread
        assert np.all(bound <= heights.min(axis=1) + 1e-4)
    assert max(counted) < skinner.num_vertices // 5
    bad = pose.copy()
    bad[7, 5] = np.nan
    assert np.isnan(skinner.lowest(bad, trans, np.array([0.0, 0.0, 1.0]), R, t))


def test_lowest_without_a_bound_uses_every_vertex(tmp_path):
    """A negative skinning weight (the loader allows small ones) voids the bound:
    every vertex is computed, the value still exact."""
    from motions.smpl_file import _ROW_SUM_TOL

    arrays = stick_model(seed=5, pose_correctives=False)
    w = arrays["weights"]
    j = int(np.argmin(w[0]))
    w[0, np.argmax(w[0])] += 0.5 * _ROW_SUM_TOL + w[0, j]
    w[0, j] = -0.5 * _ROW_SUM_TOL
    path = tmp_path / "negative.pkl"
    write_official_pkl(path, arrays)
    skinner = FixedShapeSkinner(load_body_model(path))
    pose = np.random.default_rng(2).normal(0.0, 0.4, (9, 72))
    trans = np.zeros((9, 3))
    assert skinner._joint_reach() is None
    axis = np.array([0.0, 1.0, 0.0])
    assert skinner.lowest(pose, trans, axis) == float(skinner.heights(pose, trans, axis).min())
