"""AMASS .npz in both releases, written here in their exact key layouts (formats.md §9)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.body import load_body_model
from motions.clips import load_clip
from tests.fixtures.smpl_files import stick_model

T = 12


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "stick.npz"
    np.savez(path, **stick_model(seed=5, pose_correctives=False))
    return load_body_model(path)


def _motion(seed=0):
    rng = np.random.default_rng(seed)
    yaw = np.linspace(0.0, 1.2, T)
    # An upright body in AMASS's Z-up world: Rz(yaw)·Rx(90°) (Y-up body turned to Z up).
    root = (Rotation.from_rotvec(np.outer(yaw, [0, 0, 1])) * Rotation.from_rotvec([np.pi / 2, 0, 0])).as_rotvec()
    body21 = rng.normal(0, 0.3, (T, 63))
    trans = np.cumsum(rng.normal(0, 0.02, (T, 3)), axis=0) + [1.0, 2.0, 0.9]
    betas = rng.normal(0, 0.5, 16)
    return yaw, root, body21, trans, betas


def write_smplh(path, drop=None, **extra):
    yaw, root, body21, trans, betas = _motion()
    hands = np.random.default_rng(1).normal(0, 0.2, (T, 90))
    d = dict(poses=np.concatenate([root, body21, hands], 1), trans=trans, betas=betas,
             gender=np.array("male", dtype="<U4"), mocap_framerate=np.array(120.0),
             dmpls=np.zeros((T, 8)), marker_data=np.zeros((T, 85, 3)))
    d.update(extra)
    d.pop(drop, None)
    np.savez(path, **d)
    return path


def write_smplx(path, drop=None):
    yaw, root, body21, trans, betas = _motion()
    rng = np.random.default_rng(2)
    hand, jaw, eye = rng.normal(0, 0.2, (T, 90)), rng.normal(0, 0.1, (T, 3)), np.zeros((T, 6))
    d = dict(gender=np.array("female"), surface_model_type=np.array("smplx"), mocap_frame_rate=np.array(60.0),
             mocap_time_length=np.array(T / 60.0), trans=trans,
             poses=np.concatenate([root, body21, jaw, eye, hand], 1), betas=betas, num_betas=np.array(16),
             root_orient=root, pose_body=body21, pose_hand=hand, pose_jaw=jaw, pose_eye=eye)
    d.pop(drop, None)
    np.savez(path, **d)
    return path


C = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # (x, y, z)_Z-up → (x, z, −y)_Y-up


@pytest.mark.parametrize("writer, fps", [(write_smplh, 120.0), (write_smplx, 60.0)])
def test_amass_loads_y_up_with_fps_and_shapes(tmp_path, body, writer, fps):
    path = writer(tmp_path / "clip.npz")
    yaw, root, body21, trans, betas = _motion()
    clip = load_clip(path, body=body)
    assert clip.fps == fps and clip.pose.shape == (T, 72) and clip.trans.shape == (T, 3)
    assert clip.betas.shape == (10,)
    np.testing.assert_allclose(clip.betas, betas[:10])
    np.testing.assert_allclose(clip.pose[:, 3:66], body21)
    np.testing.assert_array_equal(clip.pose[:, 66:], 0.0)  # SMPL hands: no AMASS counterpart
    # The upright Z-up root becomes a pure yaw about +Y.
    expected = Rotation.from_rotvec(np.outer(yaw, [0, 1, 0])).as_matrix()
    np.testing.assert_allclose(Rotation.from_rotvec(clip.pose[:, :3]).as_matrix(), expected, atol=1e-9)
    # Every posed vertex is the Z-up one turned by C (up to the grounding shift in y).
    zup = np.concatenate([root, body21, np.zeros((T, 6))], 1)
    want = body.forward(zup, betas[:10], trans).vertices @ C.T
    got = body.forward(clip.pose, clip.betas, clip.trans).vertices
    np.testing.assert_allclose(got[..., [0, 2]], want[..., [0, 2]], atol=1e-9)
    dy = got[..., 1] - want[..., 1]
    np.testing.assert_allclose(dy, dy.flat[0], atol=1e-9)
    assert abs(got[..., 1].min()) < 1e-9  # grounded: the lowest vertex touches y = 0


def test_amass_without_body_rotates_trans_only(tmp_path):
    clip = load_clip(write_smplh(tmp_path / "a.npz"), body=None)
    np.testing.assert_allclose(clip.trans, _motion()[3] @ C.T)


def test_amass_resamples_on_load(tmp_path, body):
    clip = load_clip(write_smplh(tmp_path / "a.npz"), fps=60.0, body=body)
    assert clip.fps == 60.0 and clip.num_frames == (T - 1) // 2 + 1


@pytest.mark.parametrize("writer, drop, named", [
    (write_smplh, "trans", "'trans'"),
    (write_smplh, "mocap_framerate", "mocap_framerate"),
    (write_smplx, "pose_body", "'pose_body'"),
    (write_smplx, "mocap_frame_rate", "mocap_frame_rate"),
])
def test_amass_missing_keys_raise_naming_file_and_key(tmp_path, body, writer, drop, named):
    path = writer(tmp_path / "broken.npz", drop=drop)
    with pytest.raises(InputError, match=named) as err:
        load_clip(path, body=body)
    assert "broken.npz" in str(err.value)


def test_amass_bad_shapes_and_foreign_npz(tmp_path, body):
    path = write_smplh(tmp_path / "short.npz", trans=np.zeros((T - 1, 3)))
    with pytest.raises(InputError, match="'trans' must be"):
        load_clip(path, body=body)
    other = tmp_path / "other.npz"
    np.savez(other, foo=np.zeros(3))
    with pytest.raises(InputError, match="neither a saved clip.*nor AMASS"):
        load_clip(other, body=body)
