"""Motion clips: what the simulator plays, and the loaders that produce them.

A `MotionClip` is SMPL axis-angle `pose (T, 72)` plus `trans (T, 3)` in metres in SMPL's
frame (Y up, ground plane y = 0, the lowest vertex of the playing body touching it),
optional `betas (10,)`, `fps`, a `kind` label and the `source` it came from.

`load_clip` reads AMASS `.npz` (both releases), BVH (retargeted, `motions.bvh`) and the
project's own `.npz` (`MotionClip.save`), telling them apart by content; `read_pose_file`
reads bare pose arrays (no clip around them) for previews.
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path
from typing import Iterator

import numpy as np
from scipy.ndimage import gaussian_filter1d, minimum_filter1d

from common.atomic import atomic_path
from common.errors import InputError
from motions.rotations import (axis_angle_to_matrix, axis_angle_to_quaternion, matrix_to_axis_angle,
                               quaternion_slerp, quaternion_to_axis_angle, rotation_about)

CLIP_FORMAT = "lidarcap-motion-clip-v1"
# SMPL joint order with left and right swapped (a mirror image swaps the sides).
MIRROR_JOINTS = np.array([0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22])
_CHUNK = 64  # frames per batched forward pass: bounds memory on long clips


@dataclasses.dataclass
class MotionClip:
    pose: np.ndarray                 # (T, 72) SMPL axis-angle
    trans: np.ndarray                # (T, 3) metres, Y up
    fps: float
    kind: str = ""
    source: str = ""
    betas: np.ndarray | None = None  # (10,)

    def __post_init__(self):
        name = self.source or self.kind or "clip"
        self.pose = _array(self.pose, "pose", name)
        self.trans = _array(self.trans, "trans", name)
        if self.pose.ndim != 2 or self.pose.shape[1] != 72 or len(self.pose) == 0:
            raise InputError(f"{name}: pose must be (T, 72) with T ≥ 1, got {self.pose.shape}")
        if self.trans.shape != (len(self.pose), 3):
            raise InputError(f"{name}: trans must be ({len(self.pose)}, 3), got {self.trans.shape}")
        if self.betas is not None:
            self.betas = _array(self.betas, "betas", name).ravel()
            if len(self.betas) > 10:
                raise InputError(f"{name}: betas must have at most 10 values, got {len(self.betas)}")
        self.fps = float(self.fps)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"{name}: fps must be a positive number, got {self.fps}")
        self.kind, self.source = str(self.kind), str(self.source)

    @property
    def num_frames(self) -> int:
        return len(self.pose)

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    def replace(self, **changes) -> "MotionClip":
        return dataclasses.replace(self, **changes)

    def segment(self, start: int, stop: int) -> "MotionClip":
        """Frames [start, stop)."""
        return self.replace(pose=self.pose[start:stop], trans=self.trans[start:stop])

    def resample(self, fps: float) -> "MotionClip":
        """The clip at another frame rate: slerp between poses, linear between translations."""
        fps = float(fps)
        if not (np.isfinite(fps) and fps > 0):
            raise InputError(f"fps: expected a positive number, got {fps}")
        T = self.num_frames
        if fps == self.fps or T == 1:
            return self.replace(fps=fps)
        n_new = int(np.floor((T - 1) * fps / self.fps + 1e-6)) + 1
        t = np.arange(n_new) * (self.fps / fps)  # in source frames
        i0 = np.minimum(np.floor(t + 1e-9).astype(int), T - 1)
        i1 = np.minimum(i0 + 1, T - 1)
        w = np.clip(t - i0, 0.0, 1.0)
        q = axis_angle_to_quaternion(self.pose.reshape(T, 24, 3))
        pose = quaternion_to_axis_angle(quaternion_slerp(q[i0], q[i1], np.repeat(w[:, None], 24, 1)))
        trans = self.trans[i0] * (1 - w[:, None]) + self.trans[i1] * w[:, None]
        return self.replace(pose=pose.reshape(n_new, 72), trans=trans, fps=fps)

    def lowest_points(self, body) -> np.ndarray:
        """Height (T,) of the lowest vertex of `body` in each frame."""
        # Rounding is monotonic, so adding the translation after the minimum gives the same
        # numbers without a pass over every vertex.
        low = np.concatenate([body.heights(self.pose[s:s + _CHUNK], self.betas).min(axis=1)
                              for s in range(0, self.num_frames, _CHUNK)])
        return low + self.trans[:, 1]

    def ground(self, body, mode: str = "clip", window: float = 1.0) -> "MotionClip":
        """Shift vertically so the body touches y = 0.

        mode 'clip': one shift, the lowest vertex over the whole clip touches the ground.
        'contact': a slowly varying shift, the lowest vertex within ±window/2 seconds of
        each frame touches it (a running minimum, blurred): jumps shorter than the window
        stay in the air, while height errors that build up over longer times (a drifting
        floor, a retarget whose legs are shorter when crouched) are taken out.
        'frame': every frame's lowest vertex touches the ground (no flight at all).
        """
        low = self.lowest_points(body)
        if mode == "clip":
            shift = -low.min()
        elif mode == "contact":
            size = max(1, int(round(window * self.fps)) | 1)
            floor = minimum_filter1d(low, size, mode="nearest")
            shift = -gaussian_filter1d(floor, window * self.fps / 4, mode="nearest")
        elif mode == "frame":
            shift = -low
        else:
            raise InputError(f"ground mode: expected 'clip', 'contact' or 'frame', got {mode!r}")
        trans = self.trans.copy()
        trans[:, 1] += shift
        return self.replace(trans=trans)

    def mirrored(self, pelvis_rest: np.ndarray | None = None) -> "MotionClip":
        """The mirror image across the x = 0 plane (left and right swap).

        A reflection maps a rotation's axis-angle (a, b, c) to (a, −b, −c); the pelvis
        at trans + J₀ is reflected, so trans needs J₀ (`pelvis_rest`; zero if omitted).
        """
        aa = self.pose.reshape(-1, 24, 3)[:, MIRROR_JOINTS] * np.array([1.0, -1.0, -1.0])
        j0 = np.zeros(3) if pelvis_rest is None else np.asarray(pelvis_rest, float)
        trans = (self.trans + j0) * np.array([-1.0, 1.0, 1.0]) - j0
        return self.replace(pose=aa.reshape(-1, 72), trans=trans)

    def turned(self, degrees: float, pelvis_rest: np.ndarray | None = None) -> "MotionClip":
        """The clip rotated about the vertical axis through the origin."""
        R = rotation_about("y", degrees)
        pose = self.pose.copy()
        pose[:, :3] = matrix_to_axis_angle(R @ axis_angle_to_matrix(pose[:, :3]))
        j0 = np.zeros(3) if pelvis_rest is None else np.asarray(pelvis_rest, float)
        trans = (self.trans + j0) @ R.T - j0
        return self.replace(pose=pose, trans=trans)

    def save(self, path: str | Path) -> Path:
        """Write the project's own .npz (atomically)."""
        path = Path(path)
        arrays = dict(clip_format=np.array(CLIP_FORMAT), pose=self.pose, trans=self.trans,
                      fps=np.array(self.fps), kind=np.array(self.kind), source=np.array(self.source))
        if self.betas is not None:
            arrays["betas"] = self.betas
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        return path


def _array(value, field: str, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: {field} contains NaN or inf")
    return arr


def posed_vertices(body, clip: MotionClip, chunk: int = _CHUNK) -> Iterator[np.ndarray]:
    """The clip's posed vertices, `chunk` frames at a time (T_chunk, V, 3)."""
    for s in range(0, clip.num_frames, chunk):
        yield body.forward(clip.pose[s:s + chunk], clip.betas, clip.trans[s:s + chunk]).vertices


def _resolve_body(body):
    if body is None or hasattr(body, "forward"):
        return body
    from motions.body import load_body_model
    return load_body_model(body)


def load_clip(path: str | Path, fps: float | None = None, joint_map=None, body="free",
              ground: str = "contact") -> MotionClip:
    """Read a BVH, an AMASS .npz or one of our own clip .npz files.

    BVH and AMASS clips are retargeted/placed for `body` (a BodyModel, 'free', or a
    model path): its rest skeleton sets the bone alignment, the root scale (BVH) and
    the pelvis offset, and the clip is grounded on it (`MotionClip.ground` mode, default
    'contact': another body's proportions put the feet a little higher or lower as the
    pose changes). `body=None` skips all of that (ideal T-pose directions, J₀ = 0, the
    source's own vertical). Our own clips load as saved. `fps` resamples; `joint_map`
    (a JointMap or a YAML path) overrides BVH detection.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: motion file not found")
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.lstrip().upper().startswith(b"HIERARCHY"):
        clip, body = _load_bvh(path, joint_map, _resolve_body(body))
    elif head.startswith(b"PK"):
        clip, body = _load_npz(path, body)
    else:
        raise InputError(f"{path}: unknown motion format; expected a BVH file (starting with "
                         "HIERARCHY) or an .npz (AMASS or a saved clip)")
    if fps is not None:
        clip = clip.resample(fps)
    return clip.ground(body, ground) if body is not None else clip


def _load_bvh(path: Path, joint_map, body):
    from motions.bvh import JointMap, load_joint_map, read_bvh, retarget
    if joint_map is not None and not isinstance(joint_map, JointMap):
        joint_map = load_joint_map(joint_map)
    bvh = read_bvh(path)
    rest = body.rest_joints() if body is not None else None
    pose, pelvis, src_fps = retarget(bvh, joint_map, rest, scale_root=body is not None)
    trans = pelvis - (rest[0] if rest is not None else 0.0)
    return MotionClip(pose, trans, src_fps, kind=path.stem, source=str(path)), body


def _load_npz(path: Path, body):
    from motions.amass import is_amass, read_amass
    try:
        with np.load(path, allow_pickle=False) as npz:
            keys = set(npz.files)
            if "clip_format" in keys:
                return _read_own(path, npz), None
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: cannot read .npz ({exc})") from None
    if not is_amass(keys):
        raise InputError(f"{path}: .npz is neither a saved clip (key 'clip_format') nor AMASS "
                         f"(key 'poses' or 'root_orient'); has {sorted(keys)}")
    body = _resolve_body(body)
    pelvis = (lambda b: body.rest_joints(b)[0]) if body is not None else None
    d = read_amass(path, pelvis)
    clip = MotionClip(d["pose"], d["trans"], d["fps"], kind=path.stem, source=str(path), betas=d["betas"])
    return clip, body


def _read_own(path: Path, npz) -> MotionClip:
    fmt = str(npz["clip_format"])
    if fmt != CLIP_FORMAT:
        raise InputError(f"{path}: clip_format {fmt!r} is not supported (expected {CLIP_FORMAT!r})")
    for key in ("pose", "trans", "fps"):
        if key not in npz.files:
            raise InputError(f"{path}: saved clip is missing key '{key}'")
    betas = npz["betas"] if "betas" in npz.files else None
    kind = str(npz["kind"]) if "kind" in npz.files else ""
    source = str(npz["source"]) if "source" in npz.files else str(path)
    return MotionClip(npz["pose"], npz["trans"], float(npz["fps"]), kind=kind, source=source, betas=betas)


def read_pose_file(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses (T, 72) and optional betas from .npy, .npz ('pose'/'poses', 'betas'), .json or .txt."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: pose file not found")
    betas = None
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            pose = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                key = next((k for k in ("pose", "poses") if k in z.files), None)
                if key is None:
                    raise InputError(f"{path}: no 'pose' or 'poses' array; found {z.files}")
                pose = z[key]
                betas = z["betas"] if "betas" in z.files else None
        elif suffix == ".json":
            obj = json.loads(path.read_text())
            if not isinstance(obj, dict) or "pose" not in obj:
                raise InputError(f"{path}: expected a JSON object with a 'pose' list (72 numbers)")
            pose = np.asarray(obj["pose"], dtype=float)
            b = obj.get("beta", obj.get("betas"))
            betas = None if b is None else np.asarray(b, dtype=float)
        elif suffix == ".txt":
            pose = np.loadtxt(path, ndmin=2)
        else:
            raise InputError(f"{path}: unknown pose file type '{suffix}'; expected .npy, .npz, .json or .txt")
    except (ValueError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: could not read poses ({exc})") from None
    pose = np.asarray(pose, dtype=float)
    if pose.ndim == 1:
        pose = pose[None]
    if pose.ndim != 2 or pose.shape[1] not in (72, 156, 165):
        raise InputError(f"{path}: field 'pose': expected shape (72,) or (T, 72), got {pose.shape}")
    return pose[:, :72], betas
