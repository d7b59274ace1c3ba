"""SMPL parameters between frames: clip time → sensor rate, SMPL world → LiDAR frame.

Motion clips are in SMPL's canonical world (Y up). LiDARHuman26M stores pose and
trans in the LiDAR frame (x forward, y left, z up; lidarcap.md §1.1): the root
orientation is rotated into that frame, and `trans` is smplx-style, so that
world vertices = SMPL(pose, β) + trans, so the pelvis sits at J0(β) + trans.
`full_joints` (`BodyModel.full_joints`) are SMPL(pose, β = 0) joints without any
translation, as in the official dump (lidarcap.md §2.2): their pelvis sits near J0(0), not at 0.
"""

from __future__ import annotations

import numpy as np

from common.errors import InputError
from motions.mjcf import WORLD_FROM_SMPL
from simulate.memo import ByIdentity
from motions.rotations import (axis_angle_to_matrix, axis_angle_to_quaternion, matrix_to_axis_angle,
                               quaternion_slerp, quaternion_to_axis_angle)

# SMPL world (Y up) → a Z-up frame, (x, y, z) → (x, −z, y): the same map as the MuJoCo humanoid's.
YUP_TO_ZUP = WORLD_FROM_SMPL


def sample_clip(pose: np.ndarray, trans: np.ndarray, fps: float,
                times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose (T, 72) and trans (T, 3) sampled at `times` (s from the clip's first frame).

    Joint rotations are slerped and translations interpolated linearly between the
    two neighbouring clip frames; times outside the clip are an error, not clamped,
    so a caller never labels frames with poses the clip does not contain.
    """
    pose = np.asarray(pose, dtype=np.float64)
    i0, w = _segments(len(pose), fps, times)
    q = _clip_quaternions(pose)
    qs = quaternion_slerp(q[i0], q[i0 + 1], np.broadcast_to(w[:, None], (len(w), 24)))
    return quaternion_to_axis_angle(qs).reshape(len(w), 72), _lerp(trans, i0, w)


def sample_trans(trans: np.ndarray, fps: float, times: np.ndarray) -> np.ndarray:
    """`sample_clip(pose, trans, fps, times)[1]` without the poses (250 times: 0.03 ms, not 1.3)."""
    return _lerp(trans, *_segments(len(trans), fps, times))


def _segments(T: int, fps: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each time's clip frame i0 and weight w towards frame i0 + 1 (times checked)."""
    times = np.asarray(times, dtype=np.float64)
    span = (T - 1) / fps
    if T < 2 or times.min() < -1e-9 or times.max() > span + 1e-9:
        raise InputError(f"clip of {T} frames at {fps} fps covers 0..{span:.3f} s; "
                         f"asked for {times.min():.3f}..{times.max():.3f} s")
    x = np.clip(times * fps, 0.0, T - 1)
    i0 = np.minimum(np.floor(x).astype(np.int64), T - 2)
    return i0, x - i0


def _lerp(trans: np.ndarray, i0: np.ndarray, w: np.ndarray) -> np.ndarray:
    trans = np.asarray(trans, dtype=np.float64)
    return trans[i0] * (1 - w)[:, None] + trans[i0 + 1] * w[:, None]


# The quaternions of recent clips' poses: a sequence samples its clip four times or more
# (sweep starts and ends, keyframes, labels), and converting a whole clip took a third of
# each call. Each entry keeps a copy of the poses, so an array changed in place cannot
# hand out the quaternions of its old values.
_QUATERNIONS: ByIdentity[tuple[np.ndarray, np.ndarray]] = ByIdentity(4)


def _clip_quaternions(pose: np.ndarray) -> np.ndarray:
    """(T, 24, 4) quaternions of a (T, 72) float64 pose array."""
    return _QUATERNIONS.get(pose, lambda p: (p.copy(), axis_angle_to_quaternion(p.reshape(len(p), 24, 3))),
                            valid=lambda kept: np.array_equal(kept[0], pose))[1]


def transform_smpl(pose: np.ndarray, trans: np.ndarray, root_joint: np.ndarray,
                   R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SMPL parameters of the body moved by the rigid map x ↦ R x + t.

    SMPL rotates the whole body about the rest root joint J0(β), so with
    R_root' = R · R_root the new translation is R (trans + J0) + t − J0.
    `root_joint` is J0 of the subject's β (body.rest_joints(betas)[0]).
    """
    pose = np.array(pose, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    single = pose.ndim == 1
    pose2 = pose.reshape(-1, 72)
    root = axis_angle_to_matrix(pose2[:, :3])
    pose2[:, :3] = matrix_to_axis_angle(R @ root)
    j0 = np.asarray(root_joint, dtype=np.float64)
    new_trans = (trans.reshape(-1, 3) + j0) @ R.T + t - j0
    if single:
        return pose2[0], new_trans[0]
    return pose2, new_trans


def facing_yaw(root_pose: np.ndarray) -> float:
    """Heading (rad, about Z) of a body's front (SMPL +Z) in the Z-up frame, root axis-angle given in SMPL world."""
    front = YUP_TO_ZUP @ axis_angle_to_matrix(np.asarray(root_pose, dtype=np.float64)) @ np.array([0.0, 0.0, 1.0])
    if np.hypot(front[0], front[1]) < 1e-6:  # lying face up or down: no horizontal front
        return float(np.arctan2(-1.0, 0.0))
    return float(np.arctan2(front[1], front[0]))
