"""The view turn (`data.view: bearing`) and its inverse.

A window is turned about the vertical through the pelvis by minus the person's bearing
from the sensor, so the sensor always lies on the same side of the network's input;
the network's outputs are turned back by the same yaw into the data's axes. The turn
of a window is also the rotation augmentation.
"""

from __future__ import annotations

import numpy as np
import torch


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def bearing(offset: np.ndarray) -> float:
    """The person's bearing (rad) in a window: the azimuth of its mean `offset` (T, 3),
    the per-frame point offsets, known at test time from the points themselves."""
    return float(np.arctan2(offset[:, 1].mean(), offset[:, 0].mean()))


def turn_window(x: np.ndarray, rotmats: np.ndarray, joints: np.ndarray, angle: float,
                pivot_at_pelvis: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn a window's points x (T, N, 3), rotations (T, 24, 3, 3) and joints (T, 24, 3)
    by `angle` about the vertical through the pelvis.

    That is exactly a new root orientation R·R0 with the same trans. Points centred on
    their centroid are turned about their own origin (`pivot_at_pelvis` False): they are
    re-centred, so the pivot is irrelevant."""
    R = rotation_z(angle)
    pelvis = joints[:, :1, :]
    pivot = pelvis if pivot_at_pelvis else np.zeros_like(pelvis)
    rotmats = rotmats.copy()
    rotmats[:, 0] = R @ rotmats[:, 0]
    return (x - pivot) @ R.T + pivot, rotmats, (joints - pelvis) @ R.T + pelvis


def turn_outputs(out: dict[str, torch.Tensor], yaw: torch.Tensor) -> dict[str, torch.Tensor]:
    """Outputs turned by `yaw` (B,) about the vertical through each frame's pelvis."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    R = torch.stack([c, -s, zero, s, c, zero, zero, zero, one], dim=-1).reshape(-1, 1, 3, 3)
    turned = dict(out)
    rot = out["rotmats"].clone()
    rot[:, :, 0] = R @ rot[:, :, 0]
    turned["rotmats"] = rot
    for key in ("joints", "joints_stage1"):
        if key in out:
            pelvis = out[key][:, :, :1]
            turned[key] = (out[key] - pelvis) @ R.transpose(-1, -2) + pelvis
    return turned
