"""BVH parsing, forward kinematics and retargeting, against hand-computed and independent FK."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.config import ConfigError
from common.errors import InputError
from motions.body import load_body_model
from motions.bvh import (CMU_3DSMAX, CMU_MOTIONBUILDER, detect_joint_map, forward_kinematics, load_joint_map,
                         read_bvh, retarget)
from tests.fixtures.smpl_files import stick_model

REPO = Path(__file__).resolve().parents[2]
CMU = REPO / "motions" / "assets" / "cmu"

# Root with ZXY rotations, A with ZYX, B with ZXY; CRLF line endings and tabs.
TINY = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT A
\t{
\t\tOFFSET 0 2 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tJOINT B
\t\t{
\t\t\tOFFSET 1 0 0
CHANNELS 3 Zrotation Xrotation Yrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 1
\t\t\t}
\t\t}
\t}
}
MOTION
Frames: 4
Frame Time: .0083333
1 2 3 0 0 0 0 0 0 0 0 0
0 0 0 90 0 0 0 90 0 0 90 0
0 0 0 90 90 0 0 0 0 0 0 0
0 0 0 0 0 0 90 90 0 0 0 0
"""
# Worked by hand with Rz90: (x,y,z)→(−y,x,z), Ry90: →(z,y,−x), Rx90: →(x,−z,y).
TINY_POSITIONS = np.array([
    [[1, 2, 3], [1, 4, 3], [2, 4, 3]],     # rest pose moved to (1, 2, 3)
    [[0, 0, 0], [-2, 0, 0], [-2, 0, -1]],  # root Rz90; A Rz·Ry90 chain; B adds Rx90
    [[0, 0, 0], [0, 0, 2], [0, 1, 2]],     # root Rz90·Rx90 (ZXY order)
    [[0, 0, 0], [0, 2, 0], [0, 2, -1]],    # A Rz90·Ry90 (ZYX order)
], dtype=float)
TINY_END = np.array([[0, 0, 1], [1, 0, 0], [1, 0, 0], [0, 1, 0]], dtype=float)  # B→End Site per frame


def write_tiny(path, text=TINY):
    path.write_bytes(text.replace("\n", "\r\n").encode())
    return path


@pytest.fixture(scope="module")
def stick_body(tmp_path_factory):
    path = tmp_path_factory.mktemp("body") / "stick.npz"
    np.savez(path, **stick_model(seed=2, pose_correctives=False))
    return load_body_model(path)


def test_tiny_bvh_parses_and_fk_matches_hand_computation(tmp_path):
    bvh = read_bvh(write_tiny(tmp_path / "tiny.bvh"))
    sk = bvh.skeleton
    assert sk.names == ("Hips", "A", "B")
    assert sk.channels[0][3:] == ("Zrotation", "Xrotation", "Yrotation")
    assert sk.channels[1] == ("Zrotation", "Yrotation", "Xrotation")
    assert bvh.num_frames == 4 and bvh.fps == 120.0
    G, P = forward_kinematics(bvh)
    np.testing.assert_allclose(P, TINY_POSITIONS, atol=1e-12)
    np.testing.assert_allclose(G[:, 2] @ sk.end_sites[2], TINY_END, atol=1e-12)


@pytest.mark.parametrize("bad, message", [
    (TINY.replace("0 0 0 90 90 0 0 0 0 0 0 0", "0 0 0 90 90 0 0 0 0 0 0"), "declares 12 channels"),
    (TINY.split("MOTION")[0], "no MOTION section"),
    (TINY.replace("Frames: 4", "Frames: 5"), "Frames: 5"),
    (TINY.replace("CHANNELS 3 Zrotation Yrotation Xrotation", "CHANNELS 3 Zrotation Yrotation Wrotation"),
     "unknown channel"),
    (TINY.replace("OFFSET 1 0 0", "OFFSET 1 0"), "expected a number"),
])
def test_malformed_bvh_raises_input_error_naming_file(tmp_path, bad, message):
    path = write_tiny(tmp_path / "bad.bvh", bad)
    with pytest.raises(InputError, match=message) as err:
        read_bvh(path)
    assert "bad.bvh" in str(err.value)


def test_channel_mismatch_names_the_line(tmp_path):
    path = write_tiny(tmp_path / "bad.bvh", TINY.replace("0 0 0 90 0 0 0 90 0 0 90 0", "0 0 0 90 0 0 0 90 0 0 90"))
    with pytest.raises(InputError, match=r"bad\.bvh:25: 11 values"):
        read_bvh(path)


def test_custom_joint_map_yaml_and_z_up(tmp_path):
    yaml_path = tmp_path / "tiny.yaml"
    yaml_path.write_text("name: tiny\nunits: 0.5\nup: z\njoints: {pelvis: Hips, spine1: A, spine2: B}\n")
    jm = load_joint_map(yaml_path)
    bvh = read_bvh(write_tiny(tmp_path / "tiny.bvh"))
    pose, pelvis, fps = retarget(bvh, jm)
    # Z up → Y up maps (x, y, z) to (x, z, −y); units scale positions.
    np.testing.assert_allclose(pelvis[0], 0.5 * np.array([1, 3, -2]))
    # Frame 3: only A turns (Rz90·Ry90 in the file's Z-up frame). SMPL spine1 = C·R·Cᵀ.
    C = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    R_file = Rotation.from_euler("ZY", [90, 90], degrees=True).as_matrix()
    got = Rotation.from_rotvec(pose[3, 9:12]).as_matrix()
    np.testing.assert_allclose(got, C @ R_file @ C.T, atol=1e-9)
    np.testing.assert_allclose(pose[3, 3:9], 0, atol=1e-12)  # unmapped hips follow the pelvis


def test_bad_joint_map_yaml_names_file_and_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("joints: {pelvis: Hips, left_thumb: X}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml.*joints.*left_thumb"):
        load_joint_map(path)
    path.write_text("joints: {left_hip: X}\n")
    with pytest.raises(ConfigError, match="pelvis"):
        load_joint_map(path)


def test_shipped_joint_map_examples_equal_builtin_maps():
    assert load_joint_map(REPO / "configs/joint_maps/cmu_motionbuilder.yaml") == CMU_MOTIONBUILDER
    assert load_joint_map(REPO / "configs/joint_maps/cmu_3dsmax.yaml") == CMU_3DSMAX


def test_unknown_skeleton_is_not_auto_detected(tmp_path):
    bvh = read_bvh(write_tiny(tmp_path / "tiny.bvh"))
    with pytest.raises(InputError, match="joint-map YAML"):
        retarget(bvh)


def _independent_fk(bvh, frames):
    """Plain per-frame FK with scipy's intrinsic Euler angles (uppercase = R1·R2·R3)."""
    sk = bvh.skeleton
    out = np.zeros((len(frames), len(sk.names), 3))
    for k, f in enumerate(frames):
        col, glob = 0, []
        for j, chans in enumerate(sk.channels):
            pos = np.zeros(3)
            order, angles = "", []
            for c in chans:
                v = bvh.values[f, col]
                col += 1
                if c.endswith("position"):
                    pos["XYZ".index(c[0])] = v
                else:
                    order += c[0]
                    angles.append(v)
            R = Rotation.from_euler(order, angles, degrees=True).as_matrix() if order else np.eye(3)
            p = sk.parents[j]
            t = sk.offsets[j] + pos
            if p < 0:
                glob.append(R)
                out[k, j] = t
            else:
                glob.append(glob[p] @ R)
                out[k, j] = out[k, p] + glob[p] @ t
    return out


LIMBS = {  # (bone start, bone end) in each release, and the SMPL joints of the same bone
    "cmu_motionbuilder": [("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot"), ("RightUpLeg", "RightLeg"),
                          ("RightLeg", "RightFoot"), ("LeftArm", "LeftForeArm"), ("LeftForeArm", "LeftHand"),
                          ("RightArm", "RightForeArm"), ("RightForeArm", "RightHand")],
    "cmu_3dsmax": [("LeftHip", "LeftKnee"), ("LeftKnee", "LeftAnkle"), ("RightHip", "RightKnee"),
                   ("RightKnee", "RightAnkle"), ("LeftShoulder", "LeftElbow"), ("LeftElbow", "LeftWrist"),
                   ("RightShoulder", "RightElbow"), ("RightElbow", "RightWrist")],
}
SMPL_LIMBS = [(1, 4), (4, 7), (2, 5), (5, 8), (16, 18), (18, 20), (17, 19), (19, 21)]
CLIPS = sorted(p.name for p in CMU.glob("*.bvh"))


def _angles_deg(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))


@pytest.mark.parametrize("name", ["02_01_walk.bvh", "cmu_131_01_start_walk_stop.bvh"])
def test_cmu_elbows_and_knees_bend_about_smpl_hinge_axes(name, stick_body):
    """CMU elbows bend about a tilted axis of the T-pose frame; after retargeting each
    SMPL knee bends about +X and each elbow about ∓Y, as SMPL's hinges do."""
    pose, _, _ = retarget(read_bvh(CMU / name), rest_joints=stick_body.rest_joints())
    aa = pose.reshape(-1, 24, 3)
    for j, axis in ((4, [1, 0, 0]), (5, [1, 0, 0]), (18, [0, -1, 0]), (19, [0, 1, 0])):
        angle = np.linalg.norm(aa[:, j], axis=1)
        bent = angle > np.radians(20)
        along = aa[bent, j] @ np.array(axis, float) / angle[bent]
        assert bent.any() and np.median(along) > 0.95, (j, np.median(along))  # within ~18° of the hinge


def test_root_scaled_by_leg_height(stick_body):
    bvh = read_bvh(CMU / "02_01_walk.bvh")
    rest = stick_body.rest_joints()
    _, plain, _ = retarget(bvh, rest_joints=rest)
    _, scaled, _ = retarget(bvh, rest_joints=rest, scale_root=True)
    off = {n: bvh.skeleton.offsets[bvh.skeleton.index(n)] for n in ("LeftUpLeg", "LeftLeg", "LeftFoot")}
    # Hips → LHipJoint (zero offset) → LeftUpLeg: hip drop + thigh + shin, in both skeletons.
    source = (abs(off["LeftUpLeg"][1]) + np.linalg.norm(off["LeftLeg"]) + np.linalg.norm(off["LeftFoot"])) * 0.0564444
    target = abs(rest[0, 1] - rest[1, 1]) + np.linalg.norm(rest[4] - rest[1]) + np.linalg.norm(rest[7] - rest[4])
    right = {n: bvh.skeleton.offsets[bvh.skeleton.index(n)] for n in ("RightUpLeg", "RightLeg", "RightFoot")}
    source_r = (abs(right["RightUpLeg"][1]) + np.linalg.norm(right["RightLeg"]) + np.linalg.norm(right["RightFoot"])) * 0.0564444
    target_r = abs(rest[0, 1] - rest[2, 1]) + np.linalg.norm(rest[5] - rest[2]) + np.linalg.norm(rest[8] - rest[5])
    np.testing.assert_allclose(scaled, plain * (target + target_r) / (source + source_r), rtol=1e-9)


@pytest.mark.parametrize("name", CLIPS)
def test_cmu_retarget_limb_directions_match_bvh_fk(name, stick_body):
    bvh = read_bvh(CMU / name)
    jm = detect_joint_map(bvh.skeleton)
    expect = "cmu_3dsmax" if "131_" in name else "cmu_motionbuilder"
    assert jm.name == expect
    skip = 1 if expect == "cmu_motionbuilder" else 0  # the added T-pose frame
    pose, pelvis, fps = retarget(bvh, rest_joints=stick_body.rest_joints())
    ideal, _, _ = retarget(bvh)
    assert fps == 120.0 and pose.shape == (bvh.num_frames - skip, 72)
    frames = np.arange(skip, bvh.num_frames, 25)
    ref = _independent_fk(bvh, frames)
    idx = {n: i for i, n in enumerate(bvh.skeleton.names)}
    smpl = stick_body.forward(pose[frames - skip]).joints
    smpl_ideal = stick_body.forward(ideal[frames - skip]).joints
    for (b0, b1), (s0, s1) in zip(LIMBS[expect], SMPL_LIMBS):
        want = ref[:, idx[b1]] - ref[:, idx[b0]]
        assert _angles_deg(smpl[:, s1] - smpl[:, s0], want).max() < 1e-4, (b0, b1)
        # Ideal T-pose directions instead of the body's: off by the body's own rest deviation.
        assert _angles_deg(smpl_ideal[:, s1] - smpl_ideal[:, s0], want).max() < 4.0, (b0, b1)
    np.testing.assert_allclose(pelvis[frames - skip], ref[:, 0] * 0.0564444, atol=1e-9)
    # The spine skeletons differ, so pelvis→neck only roughly agrees.
    neck = idx["Neck1" if skip else "Neck"]
    assert np.mean(_angles_deg(smpl[:, 12] - smpl[:, 0], ref[:, neck] - ref[:, 0])) < 15.0
