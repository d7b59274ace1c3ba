"""SMPL frame conversion and time sampling, checked against rigid geometry and plain SMPL equations."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.body import load_body_model
from simulate.frames import YUP_TO_ZUP, facing_yaw, sample_clip, sample_trans, transform_smpl
from tests.fixtures.smpl_files import stick_model, write_official_pkl


@pytest.fixture(scope="module")
def stick(tmp_path_factory):
    arrays = stick_model(seed=5)
    path = tmp_path_factory.mktemp("smpl") / "stick.pkl"
    write_official_pkl(path, arrays)
    return load_body_model(path), arrays


def test_transformed_parameters_reproduce_the_moved_mesh(stick):
    body, _ = stick
    gen = np.random.default_rng(0)
    pose = gen.normal(0, 0.5, (4, 72))
    betas = gen.normal(0, 1.0, 10)
    trans = gen.normal(0, 3.0, (4, 3))
    R = Rotation.random(random_state=1).as_matrix()
    t = np.array([12.0, -3.0, -5.2])
    before = body.forward(pose, betas, trans)
    pose2, trans2 = transform_smpl(pose, trans, body.rest_joints(betas)[0], R, t)
    after = body.forward(pose2, betas, trans2)
    np.testing.assert_allclose(after.vertices, before.vertices @ R.T + t, atol=1e-9)
    np.testing.assert_allclose(after.joints, before.joints @ R.T + t, atol=1e-9)
    # Only the root rotation changes; the body's own articulation is untouched.
    np.testing.assert_array_equal(pose2[:, 3:], pose[:, 3:])


def test_single_frame_transform(stick):
    body, _ = stick
    pose = np.random.default_rng(2).normal(0, 0.3, 72)
    R = Rotation.from_euler("z", 70, degrees=True).as_matrix() @ YUP_TO_ZUP
    pose2, trans2 = transform_smpl(pose, np.zeros(3), body.rest_joints()[0], R, np.zeros(3))
    assert pose2.shape == (72,) and trans2.shape == (3,)
    np.testing.assert_allclose(body.forward(pose2, trans=trans2).vertices[0],
                               body.forward(pose).vertices[0] @ R.T, atol=1e-9)


def test_yup_to_zup_is_a_proper_rotation_taking_up_to_up():
    np.testing.assert_allclose(YUP_TO_ZUP @ YUP_TO_ZUP.T, np.eye(3))
    assert np.isclose(np.linalg.det(YUP_TO_ZUP), 1.0)
    np.testing.assert_allclose(YUP_TO_ZUP @ [0, 1, 0], [0, 0, 1])


def test_sample_clip_interpolates_rotation_angle_and_translation():
    fps = 30.0
    T = 31
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angles = np.linspace(0.0, 1.2, T)              # linear in time → slerp is exact
    pose = np.zeros((T, 72))
    pose[:, 3 * 7:3 * 8] = angles[:, None] * axis
    trans = np.stack([np.linspace(0, 3, T), np.zeros(T), np.linspace(1, -1, T) ** 2], axis=1)
    times = np.array([0.0, 0.5 / fps, 10.25 / fps, 1.0])
    p, tr = sample_clip(pose, trans, fps, times)
    # motions.rotations.quaternion_slerp switches to normalised lerp for close
    # quaternions, which is exact to ~1e-7 rad over one 30 fps step.
    np.testing.assert_allclose(p[:, 21:24], np.outer(np.interp(times * fps, np.arange(T), angles), axis),
                               atol=1e-6)
    for c in range(3):
        np.testing.assert_allclose(tr[:, c], np.interp(times * fps, np.arange(T), trans[:, c]), atol=1e-12)
    # The translation alone is the same values, and one time's pose those of a batch.
    assert sample_trans(trans, fps, times).tobytes() == tr.tobytes()
    assert sample_clip(pose, trans, fps, times[2:3])[0].tobytes() == p[2:3].tobytes()
    np.testing.assert_allclose(p[0], pose[0], atol=1e-12)
    np.testing.assert_allclose(p[-1], pose[-1], atol=1e-12)


def test_sample_clip_refuses_times_outside_the_clip():
    pose = np.zeros((10, 72))
    with pytest.raises(InputError, match="covers"):
        sample_clip(pose, np.zeros((10, 3)), 10.0, np.array([0.0, 0.95]))
    with pytest.raises(InputError, match="covers"):
        sample_trans(np.zeros((10, 3)), 10.0, np.array([-0.1, 0.5]))


def test_facing_yaw():
    assert np.isclose(facing_yaw(np.zeros(3)), -np.pi / 2)     # SMPL +Z front → −y in Z-up
    turned = np.array([0.0, np.pi / 2, 0.0])                   # about SMPL up: front → +X
    assert np.isclose(facing_yaw(turned), 0.0)


def test_sample_clip_sees_a_pose_array_changed_in_place():
    """The clip's quaternions are kept between calls (simulate.frames._clip_quaternions):
    an array changed in place, or a new one at a reused id, is converted again."""
    gen = np.random.default_rng(4)
    pose, trans = gen.normal(0.0, 0.4, (6, 72)), gen.normal(0.0, 1.0, (6, 3))
    times = np.array([0.01, 0.07, 0.13])
    first, _ = sample_clip(pose, trans, 30.0, times)
    pose[2, 9] += 0.3
    changed, _ = sample_clip(pose, trans, 30.0, times)
    fresh, _ = sample_clip(pose.copy(), trans, 30.0, times)
    assert not np.array_equal(first, changed) and np.array_equal(changed, fresh)
