"""The motion library: every kind is finite, C1-smooth, grounded; gaits do not skate; seeds repeat."""

import numpy as np
import pytest

from common.errors import InputError
from motions.body import load_body_model
from motions.library import list_kinds, make_clip
from tests.fixtures.smpl_files import stick_model

PROCEDURAL = [k for k in list_kinds() if not k.startswith("cmu:")]
AIRBORNE = {"jumping", "running"}  # kinds with flight phases


def stick_with_soles() -> dict[str, np.ndarray]:
    """The stick figure plus a flat sole under each foot (heel to toe tip, 9 cm wide).

    The stick's own feet are two line segments; gaits roll over a sole, so the test body
    gets one: a 5 × 9 grid at y = −0.005, skinned to the ankle behind the ball of the
    foot and to the toes in front of it.
    """
    arrays = stick_model(seed=1, pose_correctives=False)
    rest = arrays["J_regressor"] @ arrays["v_template"]
    new_v, new_w = [], []
    for ankle, toes in ((7, 10), (8, 11)):
        for dx in np.linspace(-0.045, 0.045, 5):
            for z in np.linspace(-0.06, 0.20, 9):
                new_v.append([rest[ankle, 0] + dx, -0.005, z])
                w = np.zeros(24)
                w[toes if z > rest[toes, 2] else ankle] = 1.0
                new_w.append(w)
    n = len(new_v)
    out = dict(arrays)
    out["v_template"] = np.vstack([arrays["v_template"], new_v])
    out["weights"] = np.vstack([arrays["weights"], new_w])
    out["shapedirs"] = np.concatenate([arrays["shapedirs"], np.zeros((n, 3, 10))])
    out["posedirs"] = np.concatenate([arrays["posedirs"], np.zeros((n, 3, 207))])
    out["J_regressor"] = np.hstack([arrays["J_regressor"], np.zeros((24, n))])
    return out


@pytest.fixture(scope="module")
def stick(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "stick.npz"
    np.savez(path, **stick_with_soles())
    return load_body_model(path)


@pytest.fixture(scope="module")
def free():
    return load_body_model("free")


def _max_acceleration(body, clip) -> float:
    """Largest joint acceleration (m/s²) from second differences of posed joint positions."""
    joints = body.forward(clip.pose, clip.betas, clip.trans).joints
    return float(np.abs(np.diff(joints, 2, axis=0)).max() * clip.fps ** 2)


def test_at_least_the_twenty_daily_kinds_and_the_cmu_clips():
    wanted = {"walking", "running", "jogging", "swimming", "phoning", "bowing", "waving", "jumping", "squatting",
              "stretching", "kicking", "boxing", "clapping", "turning_around", "looking_around", "sit_stand",
              "picking_up", "dancing", "crossing_arms", "drinking"}
    assert wanted <= set(PROCEDURAL)
    assert {"cmu:02_01_walk", "cmu:131_01_start_walk_stop", "cmu:01_01_forward_jumps"} <= set(list_kinds())


@pytest.mark.parametrize("kind", PROCEDURAL)
def test_kind_is_finite_smooth_and_grounded(kind, stick):
    # The same motion sampled at 20 and 40 fps: for a C1 motion the acceleration estimate
    # converges (ratio ≈ 1); a kink would double it, a jump quadruple it.
    lo = make_clip(kind, seconds=3.0, fps=20.0, seed=4, body=stick, handedness="right")
    hi = make_clip(kind, seconds=3.0, fps=40.0, seed=4, body=stick, handedness="right")
    assert lo.num_frames == 60 and hi.num_frames == 120 and lo.fps == 20.0
    assert np.all(np.isfinite(lo.pose)) and np.all(np.isfinite(lo.trans))
    a_lo, a_hi = _max_acceleration(stick, lo), _max_acceleration(stick, hi)
    assert a_hi < 1.6 * a_lo + 5.0, (a_lo, a_hi)
    assert a_hi < 250.0
    low = stick.forward(hi.pose, None, hi.trans).vertices[..., 1].min(axis=1)
    assert low.min() > -0.005
    if kind in AIRBORNE:
        assert np.mean(low < 0.02) > 0.55 and low.max() > 0.03  # mostly down, but it does leave the ground
    else:
        assert low.max() < 0.02, low.max()


def _foot_slides(body, clip) -> list[float]:
    """Horizontal slide (m) of each foot over each contact interval.

    A foot's vertices are those skinned mostly to its ankle or toes; in contact are those
    within 1 cm of the ground in two consecutive frames; their mean horizontal
    displacement is summed over every run of frames with contact.
    """
    verts = body.forward(clip.pose, clip.betas, clip.trans).vertices
    owner = np.argmax(body.data.weights, axis=1)
    slides = []
    for ids in ((7, 10), (8, 11)):
        v = verts[:, np.isin(owner, ids)]
        on = v[..., 1] < 0.01
        both = on[1:] & on[:-1]
        step = np.linalg.norm(np.diff(v[..., [0, 2]], axis=0), axis=-1)
        per_frame = (step * both).sum(1) / np.maximum(both.sum(1), 1)
        total = 0.0
        for k in range(len(per_frame)):
            if both[k].any():
                total += per_frame[k]
            elif total:
                slides.append(total)
                total = 0.0
        if total:
            slides.append(total)
    return slides


@pytest.mark.parametrize("kind, style, min_speed", [
    ("walking", {}, 1.0), ("walking", {"turning": 30.0}, 0.9), ("jogging", {}, 1.6), ("running", {}, 2.3),
])
def test_gaits_move_without_skating_on_the_free_body(free, kind, style, min_speed):
    clip = make_clip(kind, seconds=2.5, fps=15.0, seed=2, body=free, handedness="right", **style)
    slides = _foot_slides(free, clip)
    assert len(slides) >= 3  # steps were taken
    assert max(slides) < 0.03, slides
    low = free.forward(clip.pose, None, clip.trans).vertices[..., 1].min(axis=1)
    assert low.min() > -0.005 and np.median(low) < 0.005
    path = np.linalg.norm(np.diff(clip.trans[:, [0, 2]], axis=0), axis=1).sum() / clip.duration
    assert path > min_speed


def test_turning_and_heading_change_the_walking_direction(stick):
    straight = make_clip("walking", seconds=3.0, fps=15.0, seed=1, body=stick, handedness="right", heading=90.0)
    d = straight.trans[-1] - straight.trans[0]
    assert d[0] > 2.0 and abs(d[2]) < 0.3 * d[0]  # heading 90° walks along +X
    turning = make_clip("walking", seconds=3.0, fps=15.0, seed=1, body=stick, handedness="right", turning=40.0)
    yaw = [np.arctan2(*np.diff(turning.trans[[k, k + 10]][:, [0, 2]], axis=0)[0]) for k in (0, 30)]
    assert np.degrees(yaw[1] - yaw[0]) == pytest.approx(40.0 * 2.0, abs=20.0)  # 2 s apart at 40°/s


def test_speed_and_amplitude_styles(stick):
    def speed(s):
        c = make_clip("walking", seconds=3.0, fps=15.0, seed=5, body=stick, speed=s)
        return np.linalg.norm(c.trans[-1, [0, 2]] - c.trans[0, [0, 2]]) / c.duration
    assert speed(1.5) > 1.3 * speed(1.0)

    def depth(a):
        c = make_clip("squatting", seconds=3.0, fps=15.0, seed=5, body=stick, amplitude=a)
        pelvis = stick.forward(c.pose, None, c.trans).joints[:, 0, 1]
        return pelvis.max() - pelvis.min()
    assert depth(0.5) == pytest.approx(0.5 * depth(1.0), rel=0.25)


def test_handedness_picks_the_waving_hand(stick):
    for hand, wrist, other in (("right", 21, 20), ("left", 20, 21)):
        clip = make_clip("waving", seconds=3.0, fps=15.0, seed=0, body=stick, handedness=hand)
        joints = stick.forward(clip.pose, None, clip.trans).joints
        assert joints[:, wrist, 1].max() > joints[:, 15, 1].max()   # above the head
        assert joints[:, other, 1].max() < joints[:, 16, 1].min()   # the other hangs below the shoulders


def test_same_seed_same_clip_and_other_seed_another(stick):
    a = make_clip("dancing", seconds=2.0, fps=15.0, seed=11, body=stick)
    b = make_clip("dancing", seconds=2.0, fps=15.0, seed=11, body=stick)
    c = make_clip("dancing", seconds=2.0, fps=15.0, seed=12, body=stick)
    np.testing.assert_array_equal(a.pose, b.pose)
    np.testing.assert_array_equal(a.trans, b.trans)
    assert not np.allclose(a.pose, c.pose)


def test_cmu_kinds_are_retargeted_windows(free):
    clip = make_clip("cmu:02_01_walk", seconds=1.0, fps=30.0, seed=0, body=free)
    assert clip.num_frames == 30 and clip.fps == 30.0 and clip.kind == "cmu:02_01_walk"
    low = free.forward(clip.pose, None, clip.trans).vertices[..., 1].min(axis=1)
    assert low.min() > -0.02 and np.median(np.abs(low)) < 0.02  # grounded ('contact' mode)
    short = make_clip("cmu:09_01_run", seconds=3.0, fps=30.0, seed=0, body=free)
    assert short.num_frames == (148 - 1) // 4 + 1  # the whole recording (T-pose frame dropped)
    assert make_clip("cmu:09_01_run", seconds=0.5, fps=30.0, seed=0, body=free, speed=2.0).num_frames == 15


@pytest.mark.parametrize("kind, style, message", [
    ("moonwalking", {}, "unknown motion kind"),
    ("cmu:99_99", {}, "no such CMU clip"),
    ("waving", {"tempo": 2}, "tempo"),
    ("waving", {"turning": 10.0}, "turning"),
    ("cmu:02_01_walk", {"amplitude": 2.0}, "amplitude"),
    ("walking", {"handedness": "both"}, "handedness"),
    ("walking", {"speed": -1}, "speed"),
])
def test_bad_kinds_and_styles_raise_input_error(stick, kind, style, message):
    with pytest.raises(InputError, match=message):
        make_clip(kind, seconds=1.0, fps=10.0, body=stick, **style)
