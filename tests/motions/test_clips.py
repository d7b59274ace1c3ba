"""MotionClip: resampling (slerp), grounding, mirroring, turning, saving and loading."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.body import load_body_model
from motions.clips import MotionClip, load_clip
from tests.fixtures.smpl_files import PARENTS, stick_model


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "stick.npz"
    np.savez(path, **stick_model(seed=7, pose_correctives=False))
    return load_body_model(path)


def _rotating_clip(T=21, fps=30.0):
    """Every joint turns at a constant rate about its own fixed axis from a random start."""
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(24, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    start = Rotation.from_rotvec(rng.normal(0, 0.6, (24, 3)))
    rate = rng.uniform(0.06, 0.24, 24)  # radians per frame
    pose = np.zeros((T, 72))
    for t in range(T):
        step = Rotation.from_rotvec(axes * (rate * t)[:, None])
        pose[t] = (start * step).as_rotvec().ravel()  # R(t) = R0·exp(t·ω)
    trans = np.stack([np.linspace(0, 2, T), 0.3 * np.sin(np.arange(T) / 3.0), np.zeros(T)], 1)
    return MotionClip(pose, trans, fps, kind="test"), start, axes, rate


def test_resample_halves_and_doubles_frame_counts():
    clip, *_ = _rotating_clip(T=21)
    half = clip.resample(15.0)
    double = clip.resample(60.0)
    assert (half.num_frames, double.num_frames) == (11, 41)
    assert half.fps == 15.0 and double.fps == 60.0
    same = lambda a, b: np.allclose(Rotation.from_rotvec(a.reshape(-1, 3)).as_matrix(),
                                    Rotation.from_rotvec(b.reshape(-1, 3)).as_matrix(), atol=1e-9)
    assert same(half.pose, clip.pose[::2]) and same(double.pose[::2], clip.pose)
    np.testing.assert_allclose(double.trans[::2], clip.trans, atol=1e-12)


def test_slerp_midpoints_are_the_half_angle_rotation():
    clip, start, axes, rate = _rotating_clip(T=21)
    double = clip.resample(60.0)
    for k in (1, 7, 39):  # odd frames lie halfway between two source frames
        t = k / 2.0
        want = (start * Rotation.from_rotvec(axes * (rate * t)[:, None])).as_matrix()
        got = Rotation.from_rotvec(double.pose[k].reshape(24, 3)).as_matrix()
        np.testing.assert_allclose(got, want, atol=1e-9)
        np.testing.assert_allclose(double.trans[k], 0.5 * (clip.trans[k // 2] + clip.trans[k // 2 + 1]))


def test_ground_clip_and_frame_modes(body):
    rng = np.random.default_rng(3)
    T = 8
    clip = MotionClip(rng.normal(0, 0.3, (T, 72)), rng.normal(0, 0.5, (T, 3)), 30.0)
    low = body.forward(clip.pose, None, clip.trans).vertices[..., 1].min(axis=1)
    g = clip.ground(body)
    low_g = body.forward(g.pose, None, g.trans).vertices[..., 1].min(axis=1)
    np.testing.assert_allclose(low_g, low - low.min(), atol=1e-12)
    f = clip.ground(body, mode="frame")
    low_f = body.forward(f.pose, None, f.trans).vertices[..., 1].min(axis=1)
    np.testing.assert_allclose(low_f, 0.0, atol=1e-12)
    np.testing.assert_array_equal(f.trans[:, [0, 2]], clip.trans[:, [0, 2]])
    with pytest.raises(InputError, match="ground mode"):
        clip.ground(body, mode="bogus")


def test_ground_contact_mode_follows_a_drifting_floor_but_keeps_a_jump(body):
    fps, T = 30.0, 150
    t = np.arange(T) / fps
    floor = 0.10 * t / t[-1]                                       # the floor rises 10 cm over 5 s
    jump = 0.25 * np.clip(np.sin(np.pi * (t - 2.0) / 0.4), 0, None) * ((t > 2.0) & (t < 2.4))
    pose = np.zeros((T, 72))
    rest_low = body.rest_vertices()[:, 1].min()
    trans = np.stack([np.zeros(T), floor + jump - rest_low + 0.3, np.zeros(T)], 1)
    clip = MotionClip(pose, trans, fps).ground(body, mode="contact", window=1.0)
    low = body.forward(clip.pose, None, clip.trans).vertices[..., 1].min(axis=1)
    standing = (t < 1.5) | (t > 2.9)
    # On the drifting floor: the running minimum lags by up to drift × window/2 = 1 cm.
    assert np.abs(low[standing & (t > 0.5) & (t < 4.5)]).max() < 0.012
    assert low[np.argmin(np.abs(t - 2.2))] == pytest.approx(0.25, abs=0.03)  # still in the air


def test_mirrored_clip_mirrors_the_skeleton(body):
    rng = np.random.default_rng(4)
    clip = MotionClip(rng.normal(0, 0.4, (5, 72)), rng.normal(0, 0.5, (5, 3)), 30.0)
    j0 = body.rest_joints()[0]
    m = clip.mirrored(pelvis_rest=j0)
    swap = [0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22]
    a = body.forward(clip.pose, None, clip.trans).joints
    b = body.forward(m.pose, None, m.trans).joints
    # The stick figure's rest joints are exactly left/right symmetric about x = 0.
    np.testing.assert_allclose(b, a[:, swap] * [-1, 1, 1], atol=1e-9)
    assert PARENTS[swap[16]] == 14  # swapping keeps the tree: right shoulder hangs off the right collar


def test_turned_clip_rotates_about_vertical(body):
    rng = np.random.default_rng(5)
    clip = MotionClip(rng.normal(0, 0.4, (4, 72)), rng.normal(0, 0.5, (4, 3)), 30.0)
    t = clip.turned(90.0, pelvis_rest=body.rest_joints()[0])
    a = body.forward(clip.pose, None, clip.trans).joints
    b = body.forward(t.pose, None, t.trans).joints
    # Ry(90°): (x, y, z) → (z, y, −x).
    np.testing.assert_allclose(b, np.stack([a[..., 2], a[..., 1], -a[..., 0]], -1), atol=1e-9)


def test_save_and_load_roundtrip(tmp_path):
    clip, *_ = _rotating_clip()
    clip.betas = np.arange(10) * 0.1
    clip.source = "unit test"
    path = clip.save(tmp_path / "out" / "clip.npz")
    assert sorted(p.name for p in path.parent.iterdir()) == ["clip.npz"]  # no temporary left behind
    back = load_clip(path)
    np.testing.assert_array_equal(back.pose, clip.pose)
    np.testing.assert_array_equal(back.trans, clip.trans)
    np.testing.assert_array_equal(back.betas, clip.betas)
    assert (back.fps, back.kind, back.source) == (30.0, "test", "unit test")
    assert load_clip(path, fps=15.0).num_frames == 11


def test_bad_clips_and_files_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="pose must be"):
        MotionClip(np.zeros((3, 69)), np.zeros((3, 3)), 30.0)
    with pytest.raises(InputError, match="trans must be"):
        MotionClip(np.zeros((3, 72)), np.zeros((2, 3)), 30.0)
    with pytest.raises(InputError, match="NaN"):
        MotionClip(np.full((3, 72), np.nan), np.zeros((3, 3)), 30.0)
    with pytest.raises(InputError, match="fps"):
        MotionClip(np.zeros((3, 72)), np.zeros((3, 3)), 0.0)
    with pytest.raises(InputError, match="not found"):
        load_clip(tmp_path / "missing.bvh")
    junk = tmp_path / "junk.txt"
    junk.write_text("hello")
    with pytest.raises(InputError, match="junk.txt: unknown motion format"):
        load_clip(junk)
    own = tmp_path / "own.npz"
    np.savez(own, clip_format=np.array("lidarcap-motion-clip-v1"), pose=np.zeros((2, 72)))
    with pytest.raises(InputError, match="own.npz: saved clip is missing key 'trans'"):
        load_clip(own)


def test_cli_list_convert_and_preview(tmp_path, capsys):
    from lidarcap.cli import main
    stick = tmp_path / "stick.npz"
    np.savez(stick, **stick_model(seed=7, pose_correctives=False))
    assert main(["motions", "list"]) == 0
    kinds = capsys.readouterr().out.split()
    assert "walking" in kinds and "cmu:02_01_walk" in kinds
    bvh = Path(__file__).resolve().parents[2] / "motions" / "assets" / "cmu" / "09_01_run.bvh"
    out = tmp_path / "run.npz"
    assert main(["motions", "convert", str(bvh), "--out", str(out), "--fps", "30", "--body", str(stick)]) == 0
    clip = load_clip(out)
    assert clip.fps == 30.0 and clip.num_frames == (148 - 1) // 4 + 1
    png, gif = tmp_path / "p.png", tmp_path / "p.gif"
    assert main(["motions", "preview", "waving", "--out", str(png), "--seconds", "1", "--fps", "10",
                 "--frames", "3", "--body", str(stick), "--handedness", "left"]) == 0
    assert main(["motions", "preview", str(out), "--out", str(gif), "--gif-fps", "5", "--body", str(stick)]) == 0
    from PIL import Image
    assert Image.open(png).size[0] > 100
    with Image.open(gif) as im:
        assert im.n_frames == len(range(0, clip.num_frames, 6))
    assert main(["motions", "preview", "waving", "--out", str(tmp_path / "x.jpg"), "--body", str(stick)]) == 2
    assert main(["motions", "convert", str(tmp_path / "missing.bvh"), "--out", str(out)]) == 2
