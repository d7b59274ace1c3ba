"""AMASS `.npz` motion files (formats.md §9), read into SMPL-24 pose and Y-up translation.

Two releases exist:
- SMPL+H: `poses (T, 156)` = root, 21 body joints, 2 × 15 hand joints; `mocap_framerate`.
- SMPL-X: `root_orient (T, 3)`, `pose_body (T, 63)`, `pose_hand`, `pose_jaw`, ...;
  `mocap_frame_rate`. (Its `poses (T, 165)` starts with the same 66 numbers.)
SMPL-24's hand joints (22, 23) have no AMASS counterpart and are set to zero.

AMASS worlds are Z up. Turning them Y up is a rigid change of world frame C
(x, y, z) → (x, z, −y) applied to the posed body. SMPL rotates the root about the rest
pelvis J₀(β) and adds `trans` afterwards, so the pelvis sits at trans + J₀, not at
trans. Rotating the world therefore gives
    root' = C·root,   trans' = C·(trans + J₀) − J₀,
which maps every posed vertex v to C·v exactly when J₀ is the pelvis of the body the
data was fitted with. `pelvis_rest` supplies J₀ (the caller passes its body's rest
pelvis for the file's betas); with another body the error is a constant offset of the
whole clip, and the vertical part of it disappears when the clip is grounded.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from common.errors import InputError
from motions.bvh import FRAME_RATE_RANGE_HZ, Z_UP_TO_Y_UP
from motions.rotations import axis_angle_to_matrix, matrix_to_axis_angle

FRAME_RATE_KEYS = ("mocap_framerate", "mocap_frame_rate")
# Fitted axis-angles stay within a few pi; far larger values are not radians at all.
MAX_AXIS_ANGLE_RAD = 100.0
# Beyond 10 km float32 positions lose millimetres; a capture volume is tens of metres.
MAX_TRANS_M = 1e4


def is_amass(keys) -> bool:
    return "poses" in keys or "root_orient" in keys


def read_amass(path: str | Path, pelvis_rest: np.ndarray | None = None) -> dict[str, np.ndarray | float]:
    """pose (T, 72) and trans (T, 3) in SMPL's Y-up frame, betas (≤10,), fps, gender.

    `pelvis_rest(betas) -> (3,)` or a fixed (3,) array gives J₀; None means J₀ = 0
    (trans is then simply rotated).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: cannot read as an AMASS .npz ({exc})") from None

    def need(key: str) -> np.ndarray:
        if key not in data:
            raise InputError(f"{path}: AMASS file is missing key '{key}' (has: {sorted(data)})")
        arr = data[key]
        # Booleans and complex numbers would convert silently; strings would not at all.
        if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
            raise InputError(f"{path}: key '{key}': expected numbers, got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{path}: key '{key}' contains NaN or inf")
        return arr

    if "root_orient" in data:
        root = need("root_orient")
        body = need("pose_body")
        _check_shape(path, "root_orient", root, 3)
        _check_shape(path, "pose_body", body, 63)
        if len(body) != len(root):
            raise InputError(f"{path}: 'pose_body' has {len(body)} frames, 'root_orient' {len(root)}")
        axis_angles = np.concatenate([root, body], axis=1)
    elif "poses" in data:
        poses = need("poses")
        if poses.ndim != 2 or poses.shape[1] < 66:
            raise InputError(f"{path}: key 'poses' must be (T, 156) or (T, 165), got {poses.shape}")
        axis_angles = poses[:, :66]
    else:
        raise InputError(f"{path}: not an AMASS file: expected key 'poses' (SMPL+H) or "
                         f"'root_orient'/'pose_body' (SMPL-X); has {sorted(data)}")
    big = np.abs(axis_angles) > MAX_AXIS_ANGLE_RAD
    if np.any(big):
        frame, col = np.argwhere(big)[0]
        raise InputError(f"{path}: pose value {axis_angles[frame, col]:g} at frame {frame}, column {col} "
                         f"exceeds {MAX_AXIS_ANGLE_RAD:g}; expected axis-angle rotations in radians")
    T = axis_angles.shape[0]
    if T == 0:
        raise InputError(f"{path}: the clip has no frames")
    trans = need("trans")
    if trans.shape != (T, 3):
        raise InputError(f"{path}: key 'trans' must be ({T}, 3) to match the poses, got {trans.shape}")
    if np.abs(trans).max() > MAX_TRANS_M:
        raise InputError(f"{path}: key 'trans' reaches {np.abs(trans).max():g}; expected metres within "
                         f"{MAX_TRANS_M:g} of the origin")
    rate_key = next((k for k in FRAME_RATE_KEYS if k in data), None)
    if rate_key is None:
        raise InputError(f"{path}: AMASS file is missing the frame rate (key 'mocap_framerate' "
                         "or 'mocap_frame_rate')")
    rate = need(rate_key)
    if rate.size != 1:
        raise InputError(f"{path}: key '{rate_key}': expected a single frame rate, got an array of "
                         f"shape {rate.shape}")
    fps = float(rate.reshape(()))
    lo, hi = FRAME_RATE_RANGE_HZ
    if not lo <= fps <= hi:
        raise InputError(f"{path}: key '{rate_key}': {fps:g} Hz is out of range; expected a frame rate "
                         f"in [{lo:g}, {hi:g}] Hz")
    betas = need("betas") if "betas" in data else np.zeros(10)
    if betas.ndim > 2 or (betas.ndim == 2 and betas.shape[0] != 1):
        raise InputError(f"{path}: key 'betas': expected one shape vector (B,), got shape {betas.shape}")
    betas = betas.ravel()[:10]
    gender = _text(path, "gender", data["gender"]) if "gender" in data else ""

    pose = np.zeros((T, 72))
    pose[:, :66] = axis_angles
    C = Z_UP_TO_Y_UP
    pose[:, :3] = matrix_to_axis_angle(C @ axis_angle_to_matrix(axis_angles[:, :3]))
    j0 = np.zeros(3)
    if pelvis_rest is not None:
        j0 = np.asarray(pelvis_rest(betas) if callable(pelvis_rest) else pelvis_rest, dtype=np.float64)
    trans_y = (trans + j0) @ C.T - j0
    return {"pose": pose, "trans": trans_y, "betas": betas, "fps": fps, "gender": gender}


def _check_shape(path: Path, key: str, arr: np.ndarray, width: int) -> None:
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"{path}: key '{key}' must be (T, {width}), got {arr.shape}")


def _text(path: Path, key: str, arr: np.ndarray) -> str:
    if arr.ndim != 0 or arr.dtype.kind not in "US":
        raise InputError(f"{path}: key '{key}': expected a string, got dtype {arr.dtype} shape {arr.shape}")
    value = arr.item()
    return value.decode("utf-8", errors="replace") if isinstance(value, bytes) else value
