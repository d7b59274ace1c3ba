"""Convert a real-data source into the project's HDF5 layout (`common.layout`).

Each reader unit (a group of KITTI frames, a tracking sequence, a Waymo segment,
a LiDARHuman26M sequence) is converted into a part file under
`OUT/.<name>.parts-<hash>/`; a rerun with the same options reuses finished parts,
and the parts are merged into `OUT/<name>.hdf5` at the end. A sidecar
`OUT/<name>.json` holds the skip summary and the source id of every sequence.

Sources without SMPL labels get zero `pose`/`shape`/`trans`/`full_joints`,
`has_labels` = False per frame and the file attribute `has_labels` = 0. Waymo
keypoints go to `keypoints`/`keypoints_mask`. Every sequence is padded to a
multiple of 16 frames by repeating its last frame (`is_pad` marks the copies).

LiDARHuman26M poses get `full_joints` = J_regressor @ SMPL(pose, β = 0) vertices
(`full_joints="regressed"`, the official dump's definition; "skeleton" is the posed
skeleton), so their pelvis sits near the body's J0(0) as in the official files.

No real source says which body part a point is on or whether its beam grazed the
silhouette, so every prepared file carries `body_label` = -1 (unknown) and
`boundary_label` = 1 for every point (docs/conventions.md): the official reader
then loads it unchanged, and its `use_boundary` product leaves the points as they are.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from common.atomic import atomic_path, write_text
from common.config import to_dict
from common.errors import InputError
from common.layout import NUM_POINTS, UNKNOWN_PART, Ragged, fix_points_num, pad_to_windows, write_split
from realdata import reader_class
from realdata.records import CropSequence, Summary

# Per-frame arrays a part file holds, besides the ragged raw points.
_FRAME_KEYS = ("pose", "shape", "trans", "point_clouds", "points_num", "full_joints", "seq_id",
               "frame_id", "is_pad", "distance", "sensor_height", "has_labels", "body_label",
               "boundary_label")
_KEYPOINT_KEYS = ("keypoints", "keypoints_mask")
# Frames per body-model call when full joints are computed from poses.
_JOINT_BATCH = 256


@dataclasses.dataclass
class PrepareResult:
    path: Path
    index_path: Path
    summary: Summary
    frames: int


def body_joints(body: str, kind: str = "regressed") -> Callable[[np.ndarray], np.ndarray]:
    """pose (T, 72) → full joints (T, 24, 3) with β = 0 and no translation, as the official dump
    (`kind`: 'regressed' or 'skeleton', motions.body.BodyModel.full_joints).

    The body model is loaded on the first call, so sources that carry their own
    joints (the official HDF5) never need one.
    """
    if kind not in ("regressed", "skeleton"):
        raise InputError(f"full_joints: expected 'regressed' or 'skeleton', got {kind!r}")
    models = []

    def joints(pose: np.ndarray) -> np.ndarray:
        if not models:
            from motions.body import load_body_model
            models.append(load_body_model(body))
        return np.concatenate([models[0].full_joints(pose[i:i + _JOINT_BATCH], kind)
                               for i in range(0, len(pose), _JOINT_BATCH)])
    return joints


def sequence_frames(seq: CropSequence, rng: np.random.Generator,
                    joints: Callable[[np.ndarray], np.ndarray] | None) -> tuple[dict[str, np.ndarray], list]:
    """Per-frame arrays of one sequence, padded to whole 16-frame windows, and its raw crops."""
    T = len(seq)
    idx = pad_to_windows(T)
    clouds = (seq.fixed_points if seq.fixed_points is not None
              else np.stack([fix_points_num(p, rng) for p in seq.points]))
    zeros = np.zeros
    f = {
        "point_clouds": clouds,
        "points_num": np.array([min(NUM_POINTS, len(p)) for p in seq.points], dtype=np.float64),
        "pose": seq.pose if seq.pose is not None else zeros((T, 72)),
        "shape": seq.shape if seq.shape is not None else zeros((T, 10)),
        "trans": seq.trans if seq.trans is not None else zeros((T, 3)),
        "frame_id": np.arange(T),
        "is_pad": zeros(T, bool),
        "distance": seq.distance,
        "sensor_height": np.full(T, np.nan if seq.sensor_height is None else seq.sensor_height),
        "has_labels": np.full(T, seq.has_labels),
        "body_label": np.full((T, NUM_POINTS), float(UNKNOWN_PART)),
        "boundary_label": np.ones((T, NUM_POINTS)),
    }
    if seq.full_joints is not None:
        f["full_joints"] = seq.full_joints
    elif seq.pose is not None:
        if joints is None:
            raise InputError(f"{seq.source_id}: labelled sequence needs a body model for full_joints")
        f["full_joints"] = joints(seq.pose)
    else:
        f["full_joints"] = zeros((T, 24, 3))
    if seq.keypoints is not None:
        f["keypoints"], f["keypoints_mask"] = seq.keypoints, seq.keypoints_mask
    out = {k: np.asarray(v)[idx] for k, v in f.items()}
    out["is_pad"] = np.arange(len(idx)) >= T
    return out, [seq.points[i] for i in idx]


def _unit_part(seqs: list[CropSequence], unit: str, seed: int,
               joints: Callable | None) -> tuple[dict[str, np.ndarray], list[dict]]:
    rng = np.random.default_rng([seed, zlib.crc32(unit.encode())])
    arrays: dict[str, list[np.ndarray]] = {}
    raw: list[np.ndarray] = []
    meta = []
    any_kp = any(s.keypoints is not None for s in seqs)
    for k, seq in enumerate(seqs):
        f, r = sequence_frames(seq, rng, joints)
        f["seq_id"] = np.full(len(r), k)
        n = len(r)
        if any_kp and "keypoints" not in f:
            f["keypoints"], f["keypoints_mask"] = np.zeros((n, 24, 3)), np.zeros((n, 24), bool)
        for key, v in f.items():
            arrays.setdefault(key, []).append(v)
        raw.extend(r)
        meta.append({"source_id": seq.source_id, "frames": seq.frame_ids})
    part = {k: np.concatenate(v) for k, v in arrays.items()}
    rows = Ragged.from_rows(raw, (3,), np.float64, f"{unit}: raw_points")
    part["raw_offsets"], part["raw_points"] = rows.offsets, rows.flat
    return part, meta


def _save_part(path: Path, part: dict[str, np.ndarray], meta: list[dict], summary: Summary) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **part, meta=json.dumps({"sequences": meta, "summary": summary.to_dict()}))


def _load_part(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        return {k: z[k] for k in z.files if k != "meta"}, meta


def prepare(dataset: str, root: str | Path, out_dir: str | Path, split: str,
            reader_kwargs: dict[str, Any] | None = None, seed: int = 0, body: str = "free",
            name: str | None = None, progress: bool = True, full_joints: str = "regressed") -> PrepareResult:
    """Convert `dataset` at `root` into `out_dir/<name>.hdf5` (name: `<dataset>_<split>`).

    `body` and `full_joints` ('regressed' or 'skeleton') define the joints of poses that
    come without them (the LiDARHuman26M release tree)."""
    from tqdm import tqdm

    reader_kwargs = dict(reader_kwargs or {})
    reader = reader_class(dataset)(root, split=split, **reader_kwargs)
    name = name or f"{dataset}_{split}"
    out_dir = Path(out_dir)
    options = {"dataset": dataset, "root": str(Path(root).resolve()), "split": split, "seed": seed,
               "body": body, "full_joints": full_joints, "reader": to_dict(reader_kwargs)}
    digest = hashlib.sha1(json.dumps(options, sort_keys=True, default=str).encode()).hexdigest()[:10]
    parts_dir = out_dir / f".{name}.parts-{digest}"
    parts_dir.mkdir(parents=True, exist_ok=True)

    summary = Summary()
    units = reader.units()
    summary.merge(reader.summary.to_dict())
    joints = body_joints(body, full_joints) if dataset == "lidarhuman26m" else None
    parts = []
    for u, unit in enumerate(tqdm(units, desc=f"prepare {name}", unit="unit", disable=not progress)):
        path = parts_dir / f"{u:06d}.npz"
        if not path.is_file():
            reader.summary = Summary()
            seqs = list(reader.unit_sequences(unit))
            part, meta = _unit_part(seqs, unit, seed, joints)
            _save_part(path, part, meta, reader.summary)
        part, meta = _load_part(path)
        summary.merge(meta["summary"])
        if meta["sequences"]:
            parts.append((part, meta["sequences"]))
    if not parts:
        raise InputError(f"{root}: no crops for {dataset} split {split!r}\n{summary.format()}")

    frames, ragged, index = _merge(parts, summary)
    has_labels = bool(frames["has_labels"].all())
    attrs = {"source": dataset, "split": split, "has_labels": int(has_labels),
             "points_frame": reader.points_frame, "options": json.dumps(options, default=str)}
    path = write_split(out_dir / f"{name}.hdf5", frames, ragged={"raw_points": ragged}, attrs=attrs)
    index_path = out_dir / f"{name}.json"
    write_text(index_path, json.dumps({**options, "summary": summary.to_dict(), "sequences": index},
                                      indent=1))
    shutil.rmtree(parts_dir)
    return PrepareResult(path, index_path, summary, len(frames["pose"]))


def _merge(parts: list[tuple[dict, list]], summary: Summary) -> tuple[dict, Ragged, list]:
    keys = set(_FRAME_KEYS)
    if any("keypoints" in p for p, _ in parts):
        keys |= set(_KEYPOINT_KEYS)
    frames: dict[str, list] = {k: [] for k in keys}
    ragged: list[Ragged] = []
    index: list[dict] = []
    for part, seqs in parts:
        n = len(part["pose"])
        for k in keys:
            if k in part:
                v = part[k]
            elif k == "keypoints":
                v = np.zeros((n, 24, 3))
            else:
                v = np.zeros((n, 24), bool)
            frames[k].append(v + len(index) if k == "seq_id" else v)
        ragged.append(Ragged(part["raw_points"], part["raw_offsets"]))
        index.extend({"seq_id": len(index) + i, **s} for i, s in enumerate(seqs))
    out = {k: np.concatenate(v) for k, v in frames.items()}
    if np.isnan(out["sensor_height"]).any():
        summary.note("sensor height unknown for some sequences; 'sensor_height' not written")
        del out["sensor_height"]
    return out, Ragged.join(ragged), index
