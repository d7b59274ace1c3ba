"""Synthetic IMU readings of a motion clip, from MuJoCo's sensors without simulating.

qpos comes from the clip; qvel and qacc are finite differences on the joint
manifold (quaternions differenced through the rotation log map, never through
Euler angles); `mujoco.mj_inverse` then evaluates the sensors. The accelerometer
reads specific force f = Rᵀ(a − g), the gyro Rᵀω, both in the site's frame,
which is the segment's SMPL frame (motions.mjcf).
"""

from __future__ import annotations

import numpy as np

from motions.mjcf import Humanoid, as_clip, build_humanoid, clip_qpos
from motions.rotations import matrix_to_axis_angle, quaternion_to_matrix


def _rot_log_rate(R_a: np.ndarray, R_b: np.ndarray, dt: float) -> np.ndarray:
    """Body-frame angular velocity taking R_a to R_b in time dt: log(R_aᵀ R_b) / dt."""
    return matrix_to_axis_angle(np.swapaxes(R_a, -1, -2) @ R_b) / dt


def _central_rate(x: np.ndarray, rate, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives (T, ...) of a sampled path.

    `rate(a, b, h)` is the velocity leading from sample a to sample b in time h.
    Interior frames use central differences (second order); the end frames take
    one-sided first differences and their neighbour's acceleration.
    """
    if len(x) < 2:
        still = rate(x, x, dt)  # zeros of the velocity's shape
        return still, still.copy()
    half = rate(x[:-1], x[1:], dt)                   # velocities at t + ½
    vel = np.empty((len(x),) + half.shape[1:])
    acc = np.zeros_like(vel)
    vel[0], vel[-1] = half[0], half[-1]
    if len(x) > 2:
        vel[1:-1] = rate(x[:-2], x[2:], 2 * dt)
        acc[1:-1] = (half[1:] - half[:-1]) / dt
        acc[0], acc[-1] = acc[1], acc[-2]
    return vel, acc


def joint_derivatives(model, qpos: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """qvel and qacc (T, nv) for a qpos trajectory (T, nq) sampled every dt seconds.

    Follows MuJoCo's velocity conventions: a free joint's linear velocity is in
    the world frame and its angular velocity in the body frame; a ball joint's
    angular velocity is in the child frame; hinges and slides are scalars.
    """
    import mujoco
    T = qpos.shape[0]
    qvel = np.zeros((T, model.nv))
    qacc = np.zeros((T, model.nv))
    linear = lambda a, b, h: (b - a) / h  # noqa: E731
    for j in range(model.njnt):
        kind = model.jnt_type[j]
        p, v = model.jnt_qposadr[j], model.jnt_dofadr[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            qvel[:, v:v + 3], qacc[:, v:v + 3] = _central_rate(qpos[:, p:p + 3], linear, dt)
            rot = quaternion_to_matrix(qpos[:, p + 3:p + 7])
            qvel[:, v + 3:v + 6], qacc[:, v + 3:v + 6] = _central_rate(rot, _rot_log_rate, dt)
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            rot = quaternion_to_matrix(qpos[:, p:p + 4])
            qvel[:, v:v + 3], qacc[:, v:v + 3] = _central_rate(rot, _rot_log_rate, dt)
        else:
            qvel[:, v:v + 1], qacc[:, v:v + 1] = _central_rate(qpos[:, p:p + 1], linear, dt)
    return qvel, qacc


def sensor_trajectory(model, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """MuJoCo's sensordata (T, nsensordata) along a trajectory, by inverse dynamics per frame."""
    import mujoco
    data = mujoco.MjData(model)
    out = np.empty((qpos.shape[0], model.nsensordata))
    for t in range(qpos.shape[0]):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        data.qacc[:] = qacc[t]
        mujoco.mj_inverse(model, data)
        out[t] = data.sensordata
    return out


def _kinematic_model(model):
    """A copy of `model` whose inverse dynamics skips contacts and limits.

    Sensors of a kinematic replay depend on qpos, qvel and qacc only; constraint
    forces would cost time and change nothing the accelerometer or gyro reads.
    """
    import copy
    import mujoco
    m = copy.copy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return m


def synthesize_imu(body, clip, betas=None, humanoid: Humanoid | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Accelerometer (T, 17, 3) in m/s² and gyro (T, 17, 3) in rad/s, in `mjcf.IMU_NAMES` order.

    `clip` is a MotionClip (pose, trans in SMPL's Y-up frame, fps, optional betas)
    or a mapping with those keys; `betas` overrides the clip's. A prebuilt
    `humanoid` for the same shape skips rebuilding the MJCF.
    """
    clip = as_clip(clip)
    if humanoid is None:
        humanoid = build_humanoid(body, clip.betas if betas is None else betas)
    qpos = clip_qpos(humanoid, clip.pose, clip.trans)
    qvel, qacc = joint_derivatives(humanoid.model, qpos, 1.0 / clip.fps)
    sensors = sensor_trajectory(_kinematic_model(humanoid.model), qpos, qvel, qacc)
    idx = humanoid.sensor_adr[:, :, None] + np.arange(3)   # (17, 2, 3)
    readings = sensors[:, idx]                              # (T, 17, 2, 3)
    return readings[:, :, 0], readings[:, :, 1]
