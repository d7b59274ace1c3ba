"""Body models: SMPL file formats, LBS against a plain reference, conventions, errors."""

import pickle
import numpy as np
import pytest
import torch

from common.errors import InputError
from motions.body import load_body_model
from motions.smpl_file import read_smpl_file
from tests.fixtures.smpl_files import reference_lbs, stick_model, write_official_pkl


@pytest.fixture(scope="module")
def stick_arrays():
    return stick_model(seed=3)


@pytest.fixture(scope="module")
def stick_pkl(tmp_path_factory, stick_arrays):
    path = tmp_path_factory.mktemp("smpl") / "SMPL_TEST.pkl"
    write_official_pkl(path, stick_arrays)
    return path


def _bodies(stick_pkl):
    return [("stick", load_body_model(stick_pkl)), ("free", load_body_model("free"))]


def test_official_pkl_loads_without_chumpy(stick_pkl, stick_arrays):
    assert "chumpy" not in __import__("sys").modules
    data = read_smpl_file(stick_pkl)
    np.testing.assert_allclose(data.v_template, stick_arrays["v_template"])
    np.testing.assert_allclose(data.J_regressor, stick_arrays["J_regressor"])
    np.testing.assert_array_equal(data.parents[1:], stick_arrays["kintree_table"][0, 1:])
    assert data.parents[0] == -1


def test_npz_and_pkl_agree(tmp_path, stick_pkl, stick_arrays):
    npz = tmp_path / "model.npz"
    np.savez(npz, **stick_arrays)
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 0.4, 72)
    betas = rng.normal(0, 1, 10)
    a = load_body_model(stick_pkl).forward(pose, betas)
    b = load_body_model(npz).forward(pose, betas)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-12)


def test_lbs_matches_plain_equations(stick_pkl, stick_arrays):
    body = load_body_model(stick_pkl)
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.5, (3, 72))
    betas = rng.normal(0, 1, 10)
    out = body.forward(poses, betas)
    for t in range(3):
        ref_v, ref_j = reference_lbs(stick_arrays, poses[t], betas)
        np.testing.assert_allclose(out.vertices[t], ref_v, atol=1e-6)
        np.testing.assert_allclose(out.joints[t], ref_j, atol=1e-6)


def test_per_frame_betas_and_trans(stick_pkl):
    body = load_body_model(stick_pkl)
    rng = np.random.default_rng(2)
    poses = rng.normal(0, 0.3, (4, 72))
    betas = rng.normal(0, 1, (4, 10))
    trans = rng.normal(0, 1, (4, 3))
    out = body.forward(poses, betas, trans)
    for t in range(4):
        single = body.forward(poses[t], betas[t], trans[t])
        np.testing.assert_allclose(out.vertices[t], single.vertices[0], atol=1e-12)
        np.testing.assert_allclose(out.joints[t], single.joints[0], atol=1e-12)


@pytest.mark.parametrize("which", ["stick", "free"])
def test_torch_matches_numpy(stick_pkl, which):
    body = load_body_model(stick_pkl if which == "stick" else "free")
    rng = np.random.default_rng(4)
    poses = rng.normal(0, 0.5, (5, 72))
    betas = rng.normal(0, 1, (5, body.num_betas))
    trans = rng.normal(0, 1, (5, 3))
    ref = body.forward(poses, betas, trans)
    tb = body.torch_module().double()
    v, j = tb(torch.as_tensor(poses), torch.as_tensor(betas), torch.as_tensor(trans))
    np.testing.assert_allclose(v.numpy(), ref.vertices, atol=1e-5)
    np.testing.assert_allclose(j.numpy(), ref.joints, atol=1e-5)
    # float32 (the training precision) still agrees to 1e-5 m, and rotation-matrix input works too
    from motions.rotations import axis_angle_to_matrix
    tb32 = body.torch_module()
    v32, _ = tb32(torch.as_tensor(axis_angle_to_matrix(poses.reshape(5, 24, 3)), dtype=torch.float32),
                  torch.as_tensor(betas, dtype=torch.float32), torch.as_tensor(trans, dtype=torch.float32))
    np.testing.assert_allclose(v32.numpy(), ref.vertices, atol=1e-5)


def test_torch_gradients_match_finite_differences(stick_pkl):
    tb = load_body_model(stick_pkl).torch_module().double()
    pose = torch.tensor(np.random.default_rng(5).normal(0, 0.4, (1, 72)), requires_grad=True)
    assert torch.autograd.gradcheck(lambda p: tb(p)[1].sum(dim=1), (pose,), eps=1e-6, atol=1e-5)


# ---- heights-only and vertex-subset skinning ---------------------------------------------

def _stick_variant(variant: str) -> dict:
    """Stick models for each skinning branch: pose correctives (rest points change per frame),
    none (rest points folded into sparse weights), and none with dense weights."""
    arrays = stick_model(seed=6, pose_correctives=variant == "correctives")
    if variant == "dense_weights":
        arrays["weights"] = 0.7 * arrays["weights"] + 0.3 / 24  # every vertex follows every joint a little
    return arrays


@pytest.mark.parametrize("betas_kind", ["none", "shared", "per_frame"])
@pytest.mark.parametrize("variant", ["correctives", "no_correctives", "dense_weights"])
def test_heights_and_vertex_subsets_match_the_plain_equations(tmp_path, variant, betas_kind):
    arrays = _stick_variant(variant)
    path = tmp_path / "stick.npz"
    np.savez(path, **arrays)
    body = load_body_model(path)
    rng = np.random.default_rng(7)
    T = 4
    poses = rng.normal(0, 0.5, (T, 72))
    trans = rng.normal(0, 1, (T, 3))
    betas = {"none": None, "shared": rng.normal(0, 1, 10), "per_frame": rng.normal(0, 1, (T, 10))}[betas_kind]
    ids = rng.choice(body.num_vertices, 25, replace=False)
    full = body.forward(poses, betas, trans)
    heights = body.heights(poses, betas, trans)
    sub = body.forward(poses, betas, trans, vertex_ids=ids)
    sub_heights = body.heights(poses, betas, trans, vertex_ids=ids)
    assert heights.shape == (T, body.num_vertices) and sub.vertices.shape == (T, 25, 3)
    assert full.vertices.flags.c_contiguous
    for t in range(T):
        b = np.zeros(10) if betas is None else betas if betas.ndim == 1 else betas[t]
        ref, ref_joints = reference_lbs(arrays, poses[t], b)
        ref += trans[t]
        # The reference's Rodrigues formula offsets each angle by ~1e-8 rad, hence 1e-7 m here.
        np.testing.assert_allclose(full.vertices[t], ref, atol=1e-7)
        np.testing.assert_allclose(heights[t], ref[:, 1], atol=1e-7)
        np.testing.assert_allclose(sub.vertices[t], ref[ids], atol=1e-7)
        np.testing.assert_allclose(sub_heights[t], ref[ids, 1], atol=1e-7)
        np.testing.assert_allclose(sub.joints[t], ref_joints + trans[t], atol=1e-7)
    # Against the full path the same sums are only taken in another order.
    np.testing.assert_allclose(heights, full.vertices[..., 1], rtol=0, atol=1e-10)
    np.testing.assert_allclose(sub.vertices, full.vertices[:, ids], rtol=0, atol=1e-10)
    np.testing.assert_allclose(sub_heights, full.vertices[:, ids, 1], rtol=0, atol=1e-10)


def test_free_body_heights_and_subsets_match_its_full_skinning():
    body = load_body_model("free")
    rng = np.random.default_rng(8)
    T = 70  # more than one product block of the clip code, and not a multiple of it
    poses = rng.normal(0, 0.4, (T, 72))
    trans = rng.normal(0, 1, (T, 3))
    ids = np.sort(rng.choice(body.num_vertices, 300, replace=False))
    d = body.data
    arrays = dict(v_template=d.v_template, shapedirs=d.shapedirs, posedirs=d.posedirs,
                  J_regressor=d.J_regressor, weights=d.weights)
    for betas in (rng.normal(0, 1, body.num_betas), rng.normal(0, 1, (T, body.num_betas))):
        full = body.forward(poses, betas, trans)
        heights = body.heights(poses, betas, trans)
        # The plain equations for one frame (a second of loops over the 13718 vertices).
        ref, _ = reference_lbs(arrays, poses[5], betas if betas.ndim == 1 else betas[5])
        np.testing.assert_allclose(heights[5], ref[:, 1] + trans[5, 1], atol=1e-7)
        np.testing.assert_allclose(full.vertices[5], ref + trans[5], atol=1e-7)
        np.testing.assert_allclose(heights, full.vertices[..., 1], rtol=0, atol=1e-9)
        sub = body.forward(poses, betas, trans, vertex_ids=ids)
        np.testing.assert_allclose(sub.vertices, full.vertices[:, ids], rtol=0, atol=1e-9)
        np.testing.assert_allclose(body.heights(poses, betas, trans, vertex_ids=ids), full.vertices[:, ids, 1],
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(sub.joints, full.joints, rtol=0, atol=0)


def test_bad_vertex_ids_raise_input_error(stick_pkl):
    body = load_body_model(stick_pkl)
    for bad in ([0, body.num_vertices], [-1], [[0, 1]], [0.5]):
        with pytest.raises(InputError, match="vertex_ids"):
            body.heights(np.zeros(72), vertex_ids=np.array(bad))


# ---- conventions, on the stick model and on the shipped free body --------------------------

def _pose(**joints):
    pose = np.zeros(72)
    for j, aa in joints.items():
        pose[3 * int(j[1:]): 3 * int(j[1:]) + 3] = aa
    return pose


def test_zero_pose_is_t_pose(stick_pkl):
    for name, body in _bodies(stick_pkl):
        j = body.forward(np.zeros(72)).joints[0]
        for s, w in ((16, 20), (17, 21)):
            d = j[w] - j[s]
            d /= np.linalg.norm(d)
            sign = 1 if s == 16 else -1
            assert d @ np.array([sign, 0, 0]) > np.cos(np.deg2rad(3)), (name, s, d)
        assert j[15, 1] > j[0, 1] > j[7, 1], name  # head above pelvis above ankle: Y up


def test_left_shoulder_up_puts_wrist_above_head(stick_pkl):
    for name, body in _bodies(stick_pkl):
        j = body.forward(_pose(j16=[0, 0, np.pi / 2])).joints[0]
        assert j[20, 1] > j[15, 1], name
        d = (j[20] - j[16]) / np.linalg.norm(j[20] - j[16])
        np.testing.assert_allclose(d, [0, 1, 0], atol=0.05)


def test_knee_bend_60_degrees(stick_pkl):
    for name, body in _bodies(stick_pkl):
        j = body.forward(_pose(j4=[np.deg2rad(60), 0, 0])).joints[0]
        thigh, shank = j[4] - j[1], j[7] - j[4]
        ang = np.degrees(np.arccos(thigh @ shank / np.linalg.norm(thigh) / np.linalg.norm(shank)))
        assert abs(ang - 60.0) < 1.0, (name, ang)
        assert shank[2] < 0, name  # a knee bends backwards (−Z) when the body faces +Z


def test_first_beta_changes_height_monotonically(stick_pkl):
    for name, body in _bodies(stick_pkl):
        heights = []
        for b0 in np.linspace(-2, 2, 9):
            betas = np.zeros(body.num_betas)
            betas[0] = b0
            v = body.forward(np.zeros(72), betas).vertices[0]
            heights.append(v[:, 1].max() - v[:, 1].min())
        assert np.all(np.diff(heights) > 0), (name, heights)


# ---- bad input --------------------------------------------------------------------------

def test_missing_key_names_file_and_key(tmp_path, stick_arrays):
    arrays = dict(stick_arrays)
    del arrays["weights"]
    path = tmp_path / "broken.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=r"broken\.npz.*weights"):
        load_body_model(path)


def test_wrong_shape_names_field(tmp_path, stick_arrays):
    arrays = dict(stick_arrays)
    arrays["shapedirs"] = arrays["shapedirs"][:-1]
    path = tmp_path / "bad_shape.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match="shapedirs.*expected shape"):
        load_body_model(path)


def test_pickle_that_is_not_smpl(tmp_path):
    path = tmp_path / "list.pkl"
    path.write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(InputError, match="not an SMPL model"):
        load_body_model(path)
    evil = tmp_path / "evil.pkl"
    evil.write_bytes(pickle.dumps({"v_template": __import__("os").getcwd}))
    with pytest.raises(InputError, match="not allowed"):
        load_body_model(evil)


def test_nan_pose_is_rejected(stick_pkl):
    body = load_body_model(stick_pkl)
    pose = np.zeros(72)
    pose[10] = np.nan
    with pytest.raises(InputError, match=r"pose: contains NaN.*\[10\]"):
        body.forward(pose)
    with pytest.raises(InputError, match="pose: expected shape"):
        body.forward(np.zeros(69))
