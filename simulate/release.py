"""The LiDARHuman26M release layout (lidarcap.md §1):

    labels/3d/segment/<seq>/NNNNNN.ply   the person's points, xyz only
    labels/3d/pose/<seq>/NNNNNN.json     {"beta": [10], "pose": [72], "trans": [3]}
    train.txt, test.txt                  sequence ids, one per line

Frame numbers are six digits and 1-based. Every file is written atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from common.atomic import write_bytes, write_text
from common.layout import check_sequence_name


def ply_bytes(points: np.ndarray, binary: bool = True) -> bytes:
    """A PLY point cloud with one 'vertex' element of double x, y, z (what plyfile/Open3D read)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    fmt = "binary_little_endian" if binary else "ascii"
    header = (f"ply\nformat {fmt} 1.0\nelement vertex {len(points)}\n"
              "property double x\nproperty double y\nproperty double z\nend_header\n").encode("ascii")
    if binary:
        return header + points.astype("<f8").tobytes()
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in points.tolist())
    return header + body.encode("ascii")


def frame_name(frame_id: int) -> str:
    return f"{frame_id + 1:06d}"


def write_sequence(root: str | Path, seq: str, frame_ids: np.ndarray, points: list[np.ndarray],
                   pose: np.ndarray, betas: np.ndarray, trans: np.ndarray, binary: bool = True) -> None:
    """One sequence's segment .ply and pose .json files; frame_ids are 0-based."""
    root = Path(root)
    check_sequence_name(seq, f"{root}: sequence name")
    seg = root / "labels" / "3d" / "segment" / seq
    lab = root / "labels" / "3d" / "pose" / seq
    for i, f in enumerate(frame_ids):
        name = frame_name(int(f))
        write_bytes(seg / f"{name}.ply", ply_bytes(points[i], binary))
        record = {"beta": betas[i].tolist(), "pose": pose[i].tolist(), "trans": trans[i].tolist()}
        write_text(lab / f"{name}.json", json.dumps(record))


def write_split_list(root: str | Path, split: str, seqs: list[str]) -> None:
    for s in seqs:
        check_sequence_name(s, f"{root}/{split}.txt: sequence name")
    write_text(Path(root) / f"{split}.txt", "".join(f"{s}\n" for s in seqs))
