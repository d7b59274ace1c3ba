"""Plausibility report: each check fires on the glitch it exists for, and a neutral clip passes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.config import ConfigError, from_dict
from motions.clips import MotionClip
from motions.plausibility import PlausibilityConfig, plausibility_report, swing_twist_degrees
from tests.fixtures.tube_body import tube_model

FPS = 30.0
J = {"left_hip": 1, "right_hip": 2, "left_knee": 4, "spine3": 9, "left_shoulder": 16, "right_shoulder": 17,
     "left_elbow": 18, "right_elbow": 19}


def set_joint(pose: np.ndarray, joint: str, rotvec) -> None:
    j = J[joint]
    pose[:, 3 * j:3 * j + 3] = rotvec


def standing(body, T: int = 45) -> MotionClip:
    """Arms down, a gentle sway of the trunk, feet flat on the ground."""
    t = np.arange(T) / FPS
    pose = np.zeros((T, 72))
    set_joint(pose, "left_shoulder", [0.0, 0.0, -np.deg2rad(75)])
    set_joint(pose, "right_shoulder", [0.0, 0.0, np.deg2rad(75)])
    pose[:, 9] = 0.05 * np.sin(2 * np.pi * 0.5 * t)[:]  # spine1 about X
    return MotionClip(pose, np.zeros((T, 3)), FPS, kind="standing").ground(body)


def check(body, humanoid, clip):
    report = plausibility_report(body, clip, humanoid=humanoid)
    json.dumps(report)  # the report is JSON-ready as it is
    return report


def test_neutral_standing_passes(body, humanoid):
    r = check(body, humanoid, standing(body))
    assert r["passed"], r
    assert abs(r["ground_penetration"]["min_height_m"]) < 1e-9
    assert r["foot_skating"]["stance_frames"] > 0 and r["foot_skating"]["max_speed_m_s"] < 1e-9


def test_sunk_clip_reports_ground_penetration(body, humanoid):
    clip = standing(body)
    sunk = clip.replace(trans=clip.trans - [0.0, 0.10, 0.0])
    r = check(body, humanoid, sunk)
    g = r["ground_penetration"]
    assert not g["passed"] and not r["passed"]
    assert g["min_height_m"] == pytest.approx(-0.10, abs=1e-9)
    assert g["frames_below"] == clip.num_frames
    assert r["foot_skating"]["passed"] and r["self_penetration"]["passed"] and r["joint_limits"]["passed"]
    assert r["ground_contact"]["passed"]


def test_hovering_clip_reports_lost_ground_contact(body, humanoid):
    clip = standing(body)
    r = check(body, humanoid, clip.replace(trans=clip.trans + [0.0, 0.08, 0.0]))
    c = r["ground_contact"]
    assert not c["passed"] and not r["passed"]
    assert c["median_lowest_height_m"] == pytest.approx(0.08, abs=1e-9) and c["grounded_fraction"] == 0.0
    assert r["ground_penetration"]["passed"]


def test_sliding_stance_foot_reports_skating(body, humanoid):
    clip = standing(body)
    pose = clip.pose.copy()
    # Left leg lifted (hip flexed, knee bent): the right foot alone stands, and the body glides.
    set_joint(pose, "left_hip", [-np.deg2rad(40), 0.0, 0.0])
    set_joint(pose, "left_knee", [np.deg2rad(80), 0.0, 0.0])
    t = np.arange(clip.num_frames) / FPS
    lifted = MotionClip(pose, clip.trans, FPS).ground(body)
    still = check(body, humanoid, lifted)
    assert still["passed"], still

    trans = lifted.trans + np.stack([1.0 * t, 0 * t, 0 * t], -1)  # 1 m/s sideways
    r = check(body, humanoid, lifted.replace(trans=trans))
    s = r["foot_skating"]
    assert not s["passed"] and not r["passed"]
    assert s["median_speed_m_s"] == pytest.approx(1.0, abs=1e-6)
    assert s["worst"]["foot"] == "right"
    assert s["skating_fraction"] == 1.0


def segment_distance(p0, p1, q0, q1, n: int = 2001) -> float:
    """Closest distance between two segments, by brute force over both parameters."""
    s = np.linspace(0, 1, n)[:, None]
    a = p0 + s * (p1 - p0)
    best = np.inf
    for b in q0 + s * (q1 - q0):
        best = min(best, np.min(np.linalg.norm(a - b, axis=1)))
    return best


def world_capsule(body, humanoid, pose, trans, name):
    j = body.joint_names.index(name)
    out = body.forward(pose, trans=trans)
    R = np.eye(3)
    chain = []
    k = j
    while k >= 0:
        chain.append(k)
        k = body.parents[k]
    for k in reversed(chain):
        R = R @ Rotation.from_rotvec(pose[3 * k:3 * k + 3]).as_matrix()
    cap = humanoid.capsules[j]
    return out.joints[0, j] + R @ cap.start, out.joints[0, j] + R @ cap.end, cap.radius


def test_arm_through_torso_reports_self_penetration(body, humanoid):
    clip = standing(body)
    T = clip.num_frames
    pose = clip.pose.copy()
    # Swing the hanging left arm on down and inwards, through the chest and belly.
    z = -np.deg2rad(np.linspace(75, 160, T))
    set_joint(pose, "left_shoulder", np.stack([0 * z, 0 * z, z], -1))
    r = check(body, humanoid, clip.replace(pose=pose))
    sp = r["self_penetration"]
    assert not sp["passed"] and not r["passed"]
    a, b = sp["worst_pair"].split("|")
    assert a in ("pelvis", "spine1", "spine2", "spine3") and b in ("left_shoulder", "left_elbow"), sp
    assert sp["frames"] < T  # it starts hanging freely at the side
    # MuJoCo's depth equals r1 + r2 − (axis distance), computed here from the fitted capsules;
    # the thinner axis is then r_thick − (axis distance) inside the thicker capsule.
    t = sp["worst_frame"]
    p0, p1, ra = world_capsule(body, humanoid, pose[t], clip.trans[t], a)
    q0, q1, rb = world_capsule(body, humanoid, pose[t], clip.trans[t], b)
    dist = segment_distance(p0, p1, q0, q1)
    assert sp["depth_m"] == pytest.approx(ra + rb - dist, abs=1e-3)
    assert sp["max_core_depth_m"] == pytest.approx(max(ra, rb) - dist, abs=1e-3)
    assert sp["max_core_depth_m"] > 0.05


def test_backward_knee_reports_joint_limit(body, humanoid):
    clip = standing(body)
    pose = clip.pose.copy()
    set_joint(pose, "left_knee", [-np.pi / 2, 0.0, 0.0])  # shin folded forward: 90° hyperextension
    bent = clip.replace(pose=pose).ground(body)
    r = check(body, humanoid, bent)
    jl = r["joint_limits"]
    assert not jl["passed"] and not r["passed"]
    worst = jl["violations"][0]
    assert (worst["joint"], worst["axis"]) == ("left_knee", "x")
    assert worst["worst_deg"] == pytest.approx(-90.0, abs=1e-6)
    # A knee hyperextends 10 deg at most (clinical range); beyond it and the 15 deg margin:
    # 90 - 10 - 15 = 65 deg too far.
    assert worst["range_deg"] == [-10.0, 135.0]
    assert worst["excess_deg"] == pytest.approx(65.0, abs=1e-6)
    assert worst["frames"] == clip.num_frames
    narrow = plausibility_report(body, bent, PlausibilityConfig(joint_limit_margin=5.0), humanoid=humanoid)
    assert narrow["joint_limits"]["violations"][0]["excess_deg"] == pytest.approx(90.0 - 10.0 - 5.0, abs=1e-6)
    # The same bend forwards is a normal knee flexion.
    pose[:, 3 * J["left_knee"]] = np.pi / 2
    assert check(body, humanoid, clip.replace(pose=pose))["joint_limits"]["passed"]


def test_swing_twist_decomposition():
    rng = np.random.default_rng(1)
    twist = rng.uniform(-1.2, 1.2, 20)
    swing = rng.uniform(-0.8, 0.8, (20, 2))
    pose = np.zeros((20, 72))
    # Left elbow (bone axis X): twist about X first, then the swing about Y and Z.
    sw = np.stack([0 * twist, swing[:, 0], swing[:, 1]], -1)
    R = Rotation.from_rotvec(sw) * Rotation.from_rotvec(np.stack([twist, 0 * twist, 0 * twist], -1))
    pose[:, 3 * J["left_elbow"]:3 * J["left_elbow"] + 3] = R.as_rotvec()
    # The right elbow carries the mirror image of the same rotation.
    pose[:, 3 * J["right_elbow"]:3 * J["right_elbow"] + 3] = R.as_rotvec() * [1.0, -1.0, -1.0]
    angles = swing_twist_degrees(pose)
    expected = np.rad2deg(np.stack([twist, swing[:, 0], swing[:, 1]], -1))
    np.testing.assert_allclose(angles[:, J["left_elbow"]], expected, atol=1e-9)
    np.testing.assert_allclose(angles[:, J["right_elbow"]], expected, atol=1e-9)


def test_config_validation():
    assert from_dict(PlausibilityConfig, {"skate_speed": 0.5}).skate_speed == 0.5
    with pytest.raises(ConfigError, match="skate_speed"):
        from_dict(PlausibilityConfig, {"skate_speed": -1.0})
    with pytest.raises(ConfigError, match="unknown"):
        from_dict(PlausibilityConfig, {"skate": 1.0})


def test_cli_check_writes_report_and_imu(body, tmp_path, capsys):
    from lidarcap.cli import main
    body_path = tmp_path / "tube.npz"
    np.savez(body_path, **tube_model())
    clip_path = standing(body).save(tmp_path / "stand.npz")
    out, imu = tmp_path / "report.json", tmp_path / "imu.npz"
    code = main(["motions", "check", str(clip_path), "--body", str(body_path), "--out", str(out), "--imu", str(imu)])
    assert code == 0, capsys.readouterr()
    assert "verdict: PASS" in capsys.readouterr().out
    assert json.loads(out.read_text())["passed"] is True
    with np.load(imu) as z:
        assert z["acc"].shape == (45, 17, 3) and list(z["names"])[0] == "head"

    sunk = standing(body)
    sunk = sunk.replace(trans=sunk.trans - [0.0, 0.1, 0.0]).save(tmp_path / "sunk.npz")
    assert main(["motions", "check", str(sunk), "--body", str(body_path)]) == 1
    assert "ground penetration  FAIL" in capsys.readouterr().out

    assert main(["motions", "check", "no-such-kind", "--body", str(body_path)]) == 2
    assert "no-such-kind" in capsys.readouterr().err


def test_touching_capsules_are_not_penetration(body, humanoid):
    import mujoco
    from motions.mjcf import clip_qpos, contact_pairs
    clip = standing(body)
    pose = clip.pose.copy()
    # Arms hanging straight down brush the chest capsule: a contact, but shallow.
    set_joint(pose, "left_shoulder", [0.0, 0.0, -np.pi / 2])
    set_joint(pose, "right_shoulder", [0.0, 0.0, np.pi / 2])
    clip = clip.replace(pose=pose)
    data = mujoco.MjData(humanoid.model)
    data.qpos[:] = clip_qpos(humanoid, pose[:1], clip.trans[:1])[0]
    touching = contact_pairs(humanoid.model, data)
    assert any({a, b} == {"spine3", "left_shoulder"} and depth > 0 for a, b, depth in touching), touching
    assert check(body, humanoid, clip)["self_penetration"]["passed"]


def test_shoulder_twist_is_measured_from_the_hanging_arm(body, humanoid):
    clip = standing(body)
    T = clip.num_frames
    hanging = Rotation.from_rotvec([0.0, 0.0, -np.pi / 2])
    # Raising the hanging arm forwards to 170° (about the body's left-right axis) is no twist
    # at all, though from the T-pose it reads as up to 170° of twist (Codman's paradox).
    flex = Rotation.from_rotvec(np.outer(-np.deg2rad(np.linspace(0, 170, T)), [1.0, 0.0, 0.0])) * hanging
    pose = clip.pose.copy()
    set_joint(pose, "left_shoulder", flex.as_rotvec())
    set_joint(pose, "right_shoulder", flex.as_rotvec() * [1.0, -1.0, -1.0])
    angles = swing_twist_degrees(pose)
    reachable = np.isfinite(angles[:, J["left_shoulder"], 0])
    np.testing.assert_allclose(angles[reachable, J["left_shoulder"], 0], 0.0, atol=1e-6)
    assert reachable.sum() > T / 2 and not reachable[-1]  # unmeasured within 60° of straight up
    assert check(body, humanoid, clip.replace(pose=pose))["joint_limits"]["passed"]
    # The hanging arm turned 130° about its own axis is beyond any humeral rotation.
    pose[:, 3 * J["left_shoulder"]:3 * J["left_shoulder"] + 3] = (
        hanging * Rotation.from_rotvec([np.deg2rad(130), 0.0, 0.0])).as_rotvec()
    worst = check(body, humanoid, clip.replace(pose=pose))["joint_limits"]["violations"][0]
    assert (worst["joint"], worst["kind"]) == ("left_shoulder", "twist")
    assert abs(worst["worst_deg"]) == pytest.approx(130.0, abs=1e-6)
