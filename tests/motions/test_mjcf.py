"""The MJCF humanoid: structure, fitted capsules, sensor sites and the SMPL ↔ MuJoCo frame mapping."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.body import FREE_BODY_PATH, load_body_model
from motions.mjcf import (IMU_NAMES, IMU_SITES, JOINT_LIMITS, WORLD_FROM_SMPL, build_humanoid, clip_qpos,
                          fit_capsules, joint_limit)
from motions.smpl_file import SMPL_JOINT_NAMES
from tests.fixtures.smpl_files import REST_JOINTS
from tests.fixtures.tube_body import LIMB_RADIUS, tube_model

LIMB_CHILD = {"left_hip": "left_knee", "right_hip": "right_knee", "left_knee": "left_ankle",
              "right_knee": "right_ankle", "left_shoulder": "left_elbow", "right_shoulder": "right_elbow",
              "left_elbow": "left_wrist", "right_elbow": "right_wrist"}


def _body(tmp_path, **kw):
    path = tmp_path / "tube.npz"
    np.savez(path, **tube_model(**kw))
    return load_body_model(path)


@pytest.fixture(scope="module")
def body(tmp_path_factory):
    return _body(tmp_path_factory.mktemp("tube"))


@pytest.fixture(scope="module")
def humanoid(body):
    return build_humanoid(body)


def test_model_structure(humanoid):
    m = humanoid.model
    assert m.nbody == 25  # world + one per SMPL joint
    assert {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, 25)} == set(SMPL_JOINT_NAMES)
    types = list(m.jnt_type)
    assert types.count(mujoco.mjtJoint.mjJNT_FREE) == 1 and types.count(mujoco.mjtJoint.mjJNT_BALL) == 23
    assert (m.nq, m.nv) == (7 + 23 * 4, 6 + 23 * 3)
    assert m.nsensor == 34 and m.nsite == 17 and len(IMU_NAMES) == 17 == len(set(IMU_NAMES))
    kinds = [m.sensor_type[i] for i in range(m.nsensor)]
    assert kinds.count(mujoco.mjtSensor.mjSENS_ACCELEROMETER) == 17
    assert kinds.count(mujoco.mjtSensor.mjSENS_GYRO) == 17
    np.testing.assert_allclose(m.opt.gravity, [0.0, 0.0, -9.81])
    # The XML stands on its own: compiling it again gives the same model.
    again = mujoco.MjModel.from_xml_string(humanoid.xml)
    assert (again.nbody, again.nq, again.nsensor, again.ngeom) == (m.nbody, m.nq, m.nsensor, m.ngeom)


def test_capsules_recover_tube_radii(body, humanoid):
    caps = fit_capsules(body)
    for j, r in LIMB_RADIUS.items():
        assert caps[j].radius == pytest.approx(r, rel=1e-6), SMPL_JOINT_NAMES[j]
    for name, child_name in LIMB_CHILD.items():
        j, child = SMPL_JOINT_NAMES.index(name), SMPL_JOINT_NAMES.index(child_name)
        bone = REST_JOINTS[child] - REST_JOINTS[j]
        axis = (caps[j].end - caps[j].start) / np.linalg.norm(caps[j].end - caps[j].start)
        # Along the bone, and as long as the tube (0.85 of the bone; the 2–98 % trim stays in the end rings).
        assert abs(axis @ bone) / np.linalg.norm(bone) > 0.999
        assert caps[j].length == pytest.approx(0.85 * np.linalg.norm(bone), rel=1e-9)
    geom_size = {mujoco.mj_id2name(humanoid.model, mujoco.mjtObj.mjOBJ_GEOM, g): humanoid.model.geom_size[g, 0]
                 for g in range(humanoid.model.ngeom)}
    assert geom_size["left_knee"] == pytest.approx(LIMB_RADIUS[4], rel=1e-5)


@pytest.mark.skipif(not FREE_BODY_PATH.is_file(), reason="the free body asset is not baked yet")
def test_free_body_capsules_are_plausible():
    body = load_body_model("free")
    caps = fit_capsules(body)
    for name in LIMB_CHILD:
        r = caps[SMPL_JOINT_NAMES.index(name)].radius
        assert 0.03 <= r <= 0.10, (name, r)
    for name in ("spine1", "spine2", "spine3", "pelvis"):
        assert 0.06 <= caps[SMPL_JOINT_NAMES.index(name)].radius <= 0.18, name
    h = build_humanoid(body)
    assert h.model.nbody == 25 and h.model.nsensor == 34


def test_sites_sit_on_their_capsules(body, humanoid):
    m = humanoid.model
    for site, sid in zip(IMU_SITES, humanoid.site_ids):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[sid])
        assert name == site.joint
        cap = humanoid.capsules[SMPL_JOINT_NAMES.index(name)]
        p = m.site_pos[sid]
        seg = cap.end - cap.start
        s = np.clip((p - cap.start) @ seg / max(seg @ seg, 1e-12), 0, 1)
        assert np.linalg.norm(p - (cap.start + s * seg)) == pytest.approx(cap.radius, rel=1e-5), site.name
        np.testing.assert_allclose(m.site_quat[sid], [1, 0, 0, 0])  # site axes = the segment's SMPL axes


def test_mujoco_pose_matches_smpl_forward_kinematics(body, humanoid):
    rng = np.random.default_rng(4)
    pose = rng.normal(0, 0.5, (3, 72))
    trans = rng.normal(0, 1.0, (3, 3))
    joints = body.forward(pose, trans=trans).joints
    qpos = clip_qpos(humanoid, pose, trans)
    m = humanoid.model
    d = mujoco.MjData(m)
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in SMPL_JOINT_NAMES]
    for t in range(3):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(d.xpos[ids], joints[t] @ WORLD_FROM_SMPL.T, atol=1e-12)
        local = Rotation.from_rotvec(pose[t].reshape(24, 3)).as_matrix()
        G = [None] * 24
        for j in range(24):
            G[j] = local[j] if body.parents[j] < 0 else G[body.parents[j]] @ local[j]
            np.testing.assert_allclose(d.xmat[ids[j]].reshape(3, 3), WORLD_FROM_SMPL @ G[j], atol=1e-12)
    # SMPL's up is MuJoCo's up, so the ground y = 0 is the plane z = 0.
    np.testing.assert_allclose(WORLD_FROM_SMPL @ [0, 1, 0], [0, 0, 1])


def test_joint_limits_cover_every_joint(humanoid):
    m = humanoid.model
    for name in SMPL_JOINT_NAMES[1:]:
        lim = joint_limit(name)
        assert lim is not None and all(lo < hi for lo, hi in zip(lim.lo, lim.hi)), name
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert m.jnt_limited[jid] and 0 < m.jnt_range[jid, 1] <= np.pi + 1e-9
    assert joint_limit("right_knee") is JOINT_LIMITS["left_knee"]
    assert joint_limit("pelvis") is None


def test_capsules_touching_at_rest_are_excluded(tmp_path):
    # Thighs of 12 cm radius on hips 20 cm apart overlap in the T-pose.
    h = build_humanoid(_body(tmp_path, radius={1: 0.12, 2: 0.12}))
    assert ("left_hip", "right_hip") in h.excluded_pairs
    assert '<exclude body1="left_hip" body2="right_hip"/>' in h.xml
    d = mujoco.MjData(h.model)
    mujoco.mj_kinematics(h.model, d)
    mujoco.mj_collision(h.model, d)
    assert d.ncon == 0


def test_joint_without_vertices_is_an_input_error(tmp_path):
    arrays = tube_model()
    arrays["weights"][:, 22] = 0.0
    arrays["weights"][arrays["weights"].sum(1) == 0, 20] = 1.0
    path = tmp_path / "handless.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match="left_hand"):
        build_humanoid(load_body_model(path))
