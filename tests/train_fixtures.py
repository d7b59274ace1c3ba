"""Synthetic LiDARCap split files for the training tests, written with the layout writer.

A body (the stick figure of tests/smpl_fixtures.py, or the free body) moves through
random smooth poses; each frame's "scan" is a random subset of the sensor-facing
half of its posed vertices plus noise, fixed to 512 points with the official rule.
Labels follow the official dump: `full_joints` = body joints at β = 0 without
trans, `trans` = the body offset.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from motions.body import BodyModel, load_body_model
from motions.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from simulate.layout import SEQ_LEN, fix_points_num, pad_to_windows, write_split
from tests.smpl_fixtures import stick_model

# SMPL is Y up facing +Z; the LiDAR frame is z up: +90° about x maps SMPL +Y to +z.
SMPL_TO_LIDAR = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def stick_body(directory: Path) -> tuple[BodyModel, Path]:
    """The stick body written as an SMPL .npz under `directory`, and its path."""
    path = Path(directory) / "stick_smpl.npz"
    if not path.exists():
        np.savez(path, **stick_model(seed=0, per_bone=6, pose_correctives=False))
    return load_body_model(path), path


def smooth_poses(rs: np.random.Generator, n: int, amplitude: float = 0.5) -> np.ndarray:
    """(n, 72) axis-angle: sums of slow sinusoids per joint, root yawing about the LiDAR z axis."""
    t = np.arange(n)[:, None]
    freq = rs.uniform(0.01, 0.06, (2, 69))        # cycles per frame (0.1–0.6 Hz at 10 fps)
    phase = rs.uniform(0, 2 * np.pi, (2, 69))
    amp = rs.uniform(0.2, 1.0, (2, 69)) * amplitude
    body = (amp[0] * np.sin(2 * np.pi * freq[0] * t + phase[0])
            + amp[1] * np.sin(2 * np.pi * freq[1] * t + phase[1]))
    yaw = rs.uniform(-np.pi, np.pi) + rs.uniform(-0.03, 0.03) * np.arange(n)
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    root = matrix_to_axis_angle(rz @ SMPL_TO_LIDAR)
    return np.concatenate([root, body], axis=1)


def posed(body: BodyModel, pose: np.ndarray, trans: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and skeleton joints (the official `full_joints` convention: the body's
    joints, β = 0) in float64, through the torch twin (much faster for big meshes)."""
    import torch

    from motions.body_torch import TorchBody

    tb = TorchBody(body.data, dtype=torch.float64)
    with torch.no_grad():
        v, j = tb(torch.as_tensor(pose, dtype=torch.float64),
                  trans=None if trans is None else torch.as_tensor(trans, dtype=torch.float64))
    return v.numpy(), j.numpy()


def scan_frames(body: BodyModel, pose: np.ndarray, trans: np.ndarray, rs: np.random.Generator,
                points: tuple[int, int] = (80, 250), noise: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """A random subset of the sensor-facing posed vertices (+ noise) fixed to 512 points,
    and the raw counts; the count range is that of the real dataset's typical frame."""
    verts, joints = posed(body, pose, trans)
    clouds, counts = [], []
    for v, pelvis in zip(verts, joints[:, 0]):
        towards = -pelvis[:2] / np.linalg.norm(pelvis[:2])   # the sensor sits at the origin
        facing = np.flatnonzero((v[:, :2] - pelvis[:2]) @ towards > -0.03)
        k = min(len(facing), int(rs.integers(points[0], points[1] + 1)))
        pts = v[rs.choice(facing, k, replace=False)] + rs.normal(0, noise, (k, 3))
        clouds.append(fix_points_num(pts, rs))
        counts.append(min(512, k))
    return np.stack(clouds), np.array(counts, dtype=float)


def library_motion(body: BodyModel, rs: np.random.Generator, n: int, kinds: tuple[str, ...],
                   facing_deg: float, fps: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A built-in library clip of a random kind and style, n frames, in the LiDAR frame:
    (pose (n, 72), trans (n, 3)) with the ground at z = 0 and the start at the origin.
    The body starts facing azimuth `facing_deg` (0 = +x)."""
    from motions.library import make_clip

    kind = str(rs.choice(kinds))
    # Library heading h turns SMPL's front (+Z) about +Y; in the z-up frame that front
    # points at azimuth h − 90°.
    clip = make_clip(kind, seconds=n / fps, fps=fps, seed=int(rs.integers(1 << 30)), body=body,
                     heading=float(facing_deg + 90.0), speed=float(rs.uniform(0.8, 1.2)))
    pose, trans = clip.pose[:n].copy(), clip.trans[:n]
    if len(pose) < n:   # a CMU recording shorter than asked: hold its last frame
        idx = np.minimum(np.arange(n), len(pose) - 1)
        pose, trans = pose[idx], trans[idx]
    # Turn the whole body (about the SMPL origin) into the z-up frame: the root rotates,
    # and trans moves so that the pelvis, the root's pivot, lands where the turn takes it.
    j0 = body.rest_joints()[0]
    pose[:, :3] = matrix_to_axis_angle(SMPL_TO_LIDAR @ axis_angle_to_matrix(pose[:, :3]))
    trans = (trans + j0) @ SMPL_TO_LIDAR.T - j0
    trans[:, :2] -= trans[0, :2]
    return pose, trans


def write_synthetic_split(path: Path, body: BodyModel, n_seq: int, seed: int,
                          frames: tuple[int, int] = (40, 70), amplitude: float = 0.5,
                          first_seq_id: int = 0, kinds: tuple[str, ...] | None = None,
                          facing_spread_deg: float = 180.0) -> Path:
    """A split of `n_seq` sequences, each padded to whole windows by repeating its last frame.

    Motions are random smooth poses, or with `kinds` clips of the built-in motion library
    that start facing the sensor ± `facing_spread_deg` (180: any heading).
    """
    rs = np.random.default_rng(seed)
    parts: dict[str, list[np.ndarray]] = {}
    for k in range(n_seq):
        n = int(rs.integers(frames[0], frames[1] + 1))
        dist = rs.uniform(12.0, 28.0)
        az = rs.uniform(-np.pi, np.pi)
        base = np.array([dist * np.cos(az), dist * np.sin(az), -4.0])
        if kinds:
            towards_sensor = np.degrees(az) + 180.0
            facing = towards_sensor + rs.uniform(-facing_spread_deg, facing_spread_deg)
            pose, trans = library_motion(body, rs, n, kinds, facing)
            trans = trans + base
        else:
            pose = smooth_poses(rs, n, amplitude)
            walk = np.linspace(0.0, rs.uniform(-1.5, 1.5), n)[:, None] * np.array([np.cos(az), np.sin(az), 0.0])
            trans = base + walk
        clouds, counts = scan_frames(body, pose, trans, rs)
        joints = posed(body, pose)[1]   # β = 0, no trans, as the official dump
        idx = pad_to_windows(n, SEQ_LEN)
        seq = dict(pose=pose, shape=np.zeros((n, 10)), trans=trans, point_clouds=clouds,
                   points_num=counts, full_joints=joints, seq_id=np.full(n, first_seq_id + k),
                   frame_id=np.arange(n), distance=np.linalg.norm((trans + joints[:, 0])[:, :2], axis=1))
        for key, arr in seq.items():
            parts.setdefault(key, []).append(arr[idx])
        parts.setdefault("is_pad", []).append(np.arange(len(idx)) >= n)
    return write_split(path, {k: np.concatenate(v) for k, v in parts.items()})


def tiny_model_config():
    """A LiDARCap small enough for unit tests on two cores (32 points, narrow layers)."""
    from train.model import LiDARCapConfig, SetAbstractionConfig

    return LiDARCapConfig(
        sa1=SetAbstractionConfig(npoint=16, radius=0.3, nsample=8, mlp=[16, 16, 32]),
        sa2=SetAbstractionConfig(npoint=8, radius=0.6, nsample=8, mlp=[32, 32, 64]),
        global_mlp=[64, 64], gru_hidden=32, gru_layers=2, stgcn_channels=[32, 16, 16])
