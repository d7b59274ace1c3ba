"""Synthetic IMU: MuJoCo sensors after mj_inverse against analytic motion and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from common.errors import InputError
from motions.imu import joint_derivatives, sensor_trajectory, synthesize_imu
from motions.mjcf import GRAVITY, IMU_NAMES

CIRCLE_XML = """<mujoco><option gravity="0 0 -9.81"/><worldbody><body name="b"><freejoint/>
<geom type="sphere" size="0.1"/><site name="s"/></body></worldbody>
<sensor><accelerometer site="s"/><gyro site="s"/></sensor></mujoco>"""
RADIUS, OMEGA = 1.0, 2.0
CIRCLE_EXPECTED = np.array([-RADIUS * OMEGA ** 2, 0.0, 9.81, 0.0, 0.0, OMEGA])


def circle_qpos(t: np.ndarray) -> np.ndarray:
    """On a circle of radius 1 m at 2 rad/s, the body's x axis pointing away from the centre."""
    th = OMEGA * t
    return np.stack([RADIUS * np.cos(th), RADIUS * np.sin(th), np.zeros_like(t),
                     np.cos(th / 2), np.zeros_like(t), np.zeros_like(t), np.sin(th / 2)], axis=-1)


def test_circle_with_exact_derivatives():
    model = mujoco.MjModel.from_xml_string(CIRCLE_XML)
    t = np.array([0.0, 0.3, 1.7])
    th = OMEGA * t
    qvel = np.stack([-OMEGA * np.sin(th), OMEGA * np.cos(th), 0 * t, 0 * t, 0 * t, OMEGA + 0 * t], -1)
    qacc = np.stack([-OMEGA ** 2 * np.cos(th), -OMEGA ** 2 * np.sin(th), 0 * t, 0 * t, 0 * t, 0 * t], -1)
    out = sensor_trajectory(model, circle_qpos(t), qvel, qacc)
    np.testing.assert_allclose(out, np.broadcast_to(CIRCLE_EXPECTED, out.shape), atol=1e-9)


def test_circle_with_finite_differences():
    model = mujoco.MjModel.from_xml_string(CIRCLE_XML)
    fps = 100.0
    qpos = circle_qpos(np.arange(50) / fps)
    qvel, qacc = joint_derivatives(model, qpos, 1.0 / fps)
    out = sensor_trajectory(model, qpos, qvel, qacc)
    # Central second differences on a circle shrink ω²r by (ωh)²/12 ≈ 3e-5 relative.
    np.testing.assert_allclose(out[1:-1], np.broadcast_to(CIRCLE_EXPECTED, out[1:-1].shape), atol=1e-3)
    # The end frames use one-sided differences: still right for the gyro, first order for the rest.
    np.testing.assert_allclose(out[[0, -1], 5], OMEGA, atol=1e-9)


def smooth_clip(fps: float, seconds: float = 1.0, seed: int = 0) -> dict:
    """Every joint swinging on its own slow sines while the body walks forward and bobs."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds * fps))) / fps
    amp = rng.uniform(0.1, 0.5, (72,))
    freq = rng.uniform(0.4, 1.2, (72,))
    phase = rng.uniform(0, 2 * np.pi, (72,))
    pose = amp * np.sin(2 * np.pi * freq * t[:, None] + phase)
    trans = np.stack([0.2 * np.sin(2 * np.pi * 0.5 * t), 0.03 * np.sin(2 * np.pi * 1.8 * t), 1.2 * t], -1)
    return {"pose": pose, "trans": trans, "fps": fps}


def global_rotations(pose: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """World rotations (T, 24, 3, 3) by chaining local ones down the tree."""
    local = Rotation.from_rotvec(pose.reshape(-1, 3)).as_matrix().reshape(pose.shape[0], 24, 3, 3)
    out = np.empty_like(local)
    for j in range(24):
        out[:, j] = local[:, j] if parents[j] < 0 else out[:, parents[j]] @ local[:, j]
    return out


def finite_difference_imu(body, humanoid, clip) -> tuple[np.ndarray, np.ndarray]:
    """Sensor readings from the sites' world paths, computed without MuJoCo's kinematics."""
    m = humanoid.model
    dt = 1.0 / clip["fps"]
    joints = body.forward(clip["pose"], trans=clip["trans"]).joints
    G = global_rotations(clip["pose"], body.parents)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.site_bodyid[s]) for s in humanoid.site_ids]
    j = np.array([body.joint_names.index(n) for n in names])
    Gs = G[:, j]                                                  # (T, 17, 3, 3), site axes = body axes
    p = joints[:, j] + np.einsum("tsab,sb->tsa", Gs, m.site_pos[humanoid.site_ids])
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt ** 2
    g = np.array([0.0, -GRAVITY, 0.0])                            # SMPL is Y up
    acc = np.einsum("tsba,tsb->tsa", Gs[1:-1], a - g)
    rel = np.swapaxes(Gs[:-2], -1, -2) @ Gs[2:]
    gyro = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(rel.shape[:3]) / (2 * dt)
    return acc, gyro


def imu_errors(body, humanoid, fps: float) -> tuple[float, float, float, float]:
    clip = smooth_clip(fps)
    acc, gyro = synthesize_imu(body, clip, humanoid=humanoid)
    acc_fd, gyro_fd = finite_difference_imu(body, humanoid, clip)
    return (np.abs(acc[1:-1] - acc_fd).max(), np.abs(gyro[1:-1] - gyro_fd).max(),
            np.abs(acc_fd).max(), np.abs(gyro_fd).max())


def test_full_body_imu_matches_site_finite_differences(body, humanoid):
    acc_err, gyro_err, acc_peak, gyro_peak = imu_errors(body, humanoid, fps=120.0)
    # Both sides are second-order differences of the same smooth motion, taken on
    # different variables (joint angles vs site paths): they agree to O(h²).
    assert acc_peak > 5.0 and gyro_peak > 2.0  # the motion is not trivially small
    assert acc_err < 0.003 * acc_peak, (acc_err, acc_peak)
    assert gyro_err < 0.003 * gyro_peak, (gyro_err, gyro_peak)


def test_imu_difference_is_second_order(body, humanoid):
    coarse = imu_errors(body, humanoid, fps=60.0)
    fine = imu_errors(body, humanoid, fps=120.0)
    # Halving the step must cut the discrepancy by about 4 (second order), not 2.
    assert coarse[0] / fine[0] > 3.0, (coarse[0], fine[0])
    assert coarse[1] / fine[1] > 3.0, (coarse[1], fine[1])


def test_standing_still_reads_gravity_and_no_rotation(body, humanoid):
    T = 5
    pose = np.zeros((T, 72))
    pose[:, 3 * 18 + 1] = -1.2  # bent left elbow: its segment frame is rotated, still static
    acc, gyro = synthesize_imu(body, {"pose": pose, "trans": np.zeros((T, 3)), "fps": 30}, humanoid=humanoid)
    G = global_rotations(pose[:1], body.parents)[0]
    up_in_site = np.stack([G[body.joint_names.index(n)].T @ [0.0, GRAVITY, 0.0] for n in
                           [mujoco.mj_id2name(humanoid.model, mujoco.mjtObj.mjOBJ_BODY, b)
                            for b in humanoid.model.site_bodyid[humanoid.site_ids]]])
    np.testing.assert_allclose(acc, np.broadcast_to(up_in_site, acc.shape), atol=1e-9)
    np.testing.assert_allclose(gyro, 0.0, atol=1e-12)
    assert acc.shape == (T, len(IMU_NAMES), 3)


def test_single_frame_and_bad_input(body, humanoid):
    acc, gyro = synthesize_imu(body, {"pose": np.zeros((1, 72)), "trans": np.zeros((1, 3)), "fps": 30},
                               humanoid=humanoid)
    np.testing.assert_allclose(np.linalg.norm(acc, axis=-1), GRAVITY)
    with pytest.raises(InputError, match="trans"):
        synthesize_imu(body, {"pose": np.zeros((4, 72)), "trans": np.zeros((3, 3)), "fps": 30}, humanoid=humanoid)
    with pytest.raises(InputError, match="fps"):
        synthesize_imu(body, {"pose": np.zeros((4, 72)), "trans": np.zeros((4, 3)), "fps": 0}, humanoid=humanoid)
    with pytest.raises(InputError, match="pose"):
        synthesize_imu(body, {"pose": np.zeros((4, 69)), "trans": np.zeros((4, 3)), "fps": 30}, humanoid=humanoid)
