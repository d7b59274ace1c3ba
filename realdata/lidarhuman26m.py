"""LiDARHuman26M: the release tree or an official-layout HDF5 file (lidarcap.md §1–2).

Release tree: `labels/3d/segment/<seq>/NNNNNN.ply` (segmented person points,
LiDAR frame) and `labels/3d/pose/<seq>/NNNNNN.json` ({"beta", "pose", "trans"}),
with `train.txt`/`test.txt` sequence lists at the root. `images/` and depth
folders are never needed. Without the split files the official split is used
(test = 7, 24, 29, 41; train = every other sequence found).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import numpy as np

from common.errors import InputError
from realdata.boxes import horizontal_range
from realdata.records import CropSequence, Reader, Summary, contiguous_runs

FRAME_RATE_HZ = 10.0
OFFICIAL_TEST = (7, 24, 29, 41)
OFFICIAL_TRAIN = (5, 6, 8, 25, 26, 27, 28, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 42)
# Sensor above ground per sequence, from the floor heights of lidarcap.md §1.3.
SENSOR_HEIGHT = {**{s: 4.9 for s in (5, 6, 7, 8, 39, 40, 41, 42)},
                 **{s: 5.7 for s in (24, 25, 26, 27)},
                 **{s: 6.5 for s in range(28, 39)}}
SPLITS = ("train", "test", "all")
WINDOW = 16   # official HDF5 files without sequence ids are read as windows of 16

_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_ply_points(path: str | Path) -> np.ndarray:
    """xyz (N, 3) float64 of the `vertex` element of an ascii or binary PLY file."""
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise InputError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    body_start = data.find(b"\n", end) + 1
    if body_start == 0:
        raise InputError(f"{path}: PLY header ends without a newline after 'end_header'")
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, str | None]]]] = []
    for line in data[:end].decode("ascii", errors="replace").splitlines()[1:]:
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format" and len(tok) >= 2:
            fmt = tok[1]
        elif tok[0] == "element" and len(tok) == 3:
            if not tok[2].isdigit():
                raise InputError(f"{path}: PLY element {tok[1]!r}: expected a count >= 0, got {tok[2]!r}")
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property" and elements:
            # A list property has no fixed size; it is recorded with type None.
            elements[-1][2].append((tok[-1], None if tok[1] == "list" else tok[1]))
        else:
            raise InputError(f"{path}: malformed PLY header line {line!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"{path}: unsupported PLY format {fmt!r}")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise InputError(f"{path}: PLY file has no 'vertex' element")
    vi = names.index("vertex")
    _, count, props = elements[vi]
    prop_names = [p[0] for p in props]
    for axis in "xyz":
        if axis not in prop_names:
            raise InputError(f"{path}: PLY vertex element has no property '{axis}'")
    if any(t is None for _, t in props) or any(t is None for e in elements[:vi] for _, t in e[2]):
        raise InputError(f"{path}: list properties before or in the vertex element are not supported")
    unknown = [t for e in elements[:vi + 1] for _, t in e[2] if t not in _PLY_TYPES]
    if unknown:
        raise InputError(f"{path}: unknown PLY property type(s) {unknown}")
    if fmt == "ascii":
        lines = data[body_start:].decode("ascii", errors="replace").splitlines()
        skip = sum(e[1] for e in elements[:vi])
        rows = lines[skip:skip + count]
        try:
            table = np.array(" ".join(rows).split(), dtype=np.float64)
        except ValueError:
            raise InputError(f"{path}: non-numeric vertex data") from None
        if len(rows) < count or table.size != count * len(props):
            raise InputError(f"{path}: expected {count} vertex rows of {len(props)} values")
        table = table.reshape(count, len(props))
        return table[:, [prop_names.index(a) for a in "xyz"]]
    order = "<" if fmt == "binary_little_endian" else ">"

    def dtype(ps):
        return np.dtype([(n, order + _PLY_TYPES[t]) for n, t in ps])

    offset = body_start + sum(e[1] * dtype(e[2]).itemsize for e in elements[:vi])
    dt = dtype(props)
    if len(data) < offset + count * dt.itemsize:
        raise InputError(f"{path}: file is shorter than its {count} vertices; truncated?")
    rec = np.frombuffer(data, dtype=dt, count=count, offset=offset)
    return np.stack([rec[a].astype(np.float64) for a in "xyz"], axis=1)


def read_pose_json(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pose (72,), beta (10,), trans (3,)) from a release pose file."""
    path = Path(path)
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    out = []
    for key, n in (("pose", 72), ("beta", 10), ("trans", 3)):
        if not isinstance(d, dict) or key not in d:
            raise InputError(f"{path}: missing key '{key}'")
        try:
            v = np.asarray(d[key], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{path}: key '{key}': expected {n} numbers") from None
        if v.size != n or not np.all(np.isfinite(v)):
            raise InputError(f"{path}: key '{key}': expected {n} finite numbers, got {v.size}")
        out.append(v)
    return out[0], out[1], out[2]


def _read_ids(path: Path) -> list[int]:
    ids = []
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 list of sequence ids ({exc})") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        if line.strip():
            try:
                ids.append(int(line.strip()))
            except ValueError:
                raise InputError(f"{path}:{lineno}: expected a sequence id, got {line.strip()!r}") from None
    return ids


def _numbered(folder: Path, suffix: str) -> dict[int, Path]:
    """Files `NNNNNN<suffix>` of a folder keyed by their number."""
    out = {}
    for p in folder.glob(f"*{suffix}"):
        if p.stem.isdigit():
            out[int(p.stem)] = p
    return out


class LiDARHuman26M(Reader):
    """Release tree (a directory) or an official-layout HDF5 file.

    `split` and `sequences` select sequences of a release tree; an HDF5 file is
    one split already and is read whole.
    """

    name = "lidarhuman26m"

    def __init__(self, root: str | Path, split: str = "test", sequences: tuple[int, ...] = (),
                 min_length: int = 1) -> None:
        if split not in SPLITS:
            raise InputError(f"split: {split!r} is not allowed; expected one of {list(SPLITS)}")
        self.root = Path(root)
        self.split = split
        self.only = tuple(int(s) for s in sequences)
        self.min_length = min_length
        self.summary = Summary()

    def units(self) -> list[str]:
        return [self.root.name] if self.root.is_file() else [str(s) for s in self.split_ids()]

    def unit_sequences(self, unit: str) -> Iterator[CropSequence]:
        if self.root.is_file():
            yield from self._from_hdf5()
        else:
            yield from self._release_sequence(int(unit))

    # ------------------------------------------------------------ release tree

    def split_ids(self) -> list[int]:
        """Sequence ids of the chosen split."""
        seg_root = self.root / "labels" / "3d" / "segment"
        if not seg_root.is_dir():
            raise InputError(f"{self.root}: expected the release layout labels/3d/segment/<seq>/")
        present = sorted(int(p.name) for p in seg_root.iterdir() if p.is_dir() and p.name.isdigit())
        lists = {}
        for name in ("train", "test"):
            f = self.root / f"{name}.txt"
            lists[name] = _read_ids(f) if f.is_file() else None
        if lists["test"] is None:
            lists["test"] = list(OFFICIAL_TEST)
            self.summary.note("no test.txt: official test split 7, 24, 29, 41")
        if lists["train"] is None:
            lists["train"] = [s for s in present if s not in lists["test"]]
            self.summary.note("no train.txt: train = every sequence not in the test split")
        if self.only:
            return list(self.only)
        if self.split == "all":
            return sorted(set(lists["train"]) | set(lists["test"]))
        return lists[self.split]

    def _seq_dir(self, kind: str, seq: int) -> Path | None:
        base = self.root / "labels" / "3d" / kind
        for cand in (base / str(seq), base / f"{seq:02d}", base / f"{seq:03d}"):
            if cand.is_dir():
                return cand
        return None

    def _release_sequence(self, seq: int) -> Iterator[CropSequence]:
        seg_dir, pose_dir = self._seq_dir("segment", seq), self._seq_dir("pose", seq)
        if seg_dir is None or pose_dir is None:
            self.summary.skip("sequence folder missing (segment or pose)", str(seq))
            return
        plys, poses = _numbered(seg_dir, ".ply"), _numbered(pose_dir, ".json")
        for f in sorted(set(plys) - set(poses)):
            self.summary.skip("segment frame without pose json", str(plys[f]))
        for f in sorted(set(poses) - set(plys)):
            self.summary.skip("pose frame without segment ply", str(poses[f]))
        frames = []
        for f in sorted(set(plys) & set(poses)):
            pts = read_ply_points(plys[f])
            finite = np.isfinite(pts).all(axis=1)
            if not finite.all():
                self.summary.warn("NaN/inf points dropped", str(plys[f]), int((~finite).sum()))
                pts = pts[finite]
            if len(pts) == 0:
                self.summary.skip("no points", str(plys[f]))
                continue
            frames.append((f, pts, *read_pose_json(poses[f])))
        for run in contiguous_runs([fr[0] for fr in frames]):
            part = frames[run]
            if len(part) < self.min_length:
                self.summary.skip(f"run shorter than {self.min_length} frames",
                                  f"{seq}/{part[0][0]:06d}", len(part))
                continue
            yield self._sequence(seq, part)

    def _sequence(self, seq: int, part: list) -> CropSequence:
        ids = np.array([p[0] for p in part])
        points = [p[1] for p in part]
        s = CropSequence(
            source=self.name, source_id=f"{self.name}/{seq}/{ids[0]:06d}",
            frame_ids=[f"{seq}/{i:06d}" for i in ids], points=points,
            timestamps=(ids - 1) / FRAME_RATE_HZ,
            distance=horizontal_range(np.stack([0.5 * (p.min(0) + p.max(0)) for p in points])),
            pose=np.stack([p[2] for p in part]), shape=np.stack([p[3] for p in part]),
            trans=np.stack([p[4] for p in part]), sensor_height=SENSOR_HEIGHT.get(seq))
        self.summary.keep(s)
        return s

    # ------------------------------------------------------------ official HDF5

    def _from_hdf5(self) -> Iterator[CropSequence]:
        import h5py

        from common.layout import NUM_POINTS, read_split

        with h5py.File(self.root, "r") as h5:
            extras = [k for k in ("seq_id", "is_pad", "frame_id") if k in h5]
        data = read_split(self.root, keys=None)
        data.update(read_split(self.root, keys=extras) if extras else {})
        n = len(data["pose"])
        keep = ~data["is_pad"].astype(bool) if "is_pad" in data else np.ones(n, bool)
        if "seq_id" in data:
            groups = [np.flatnonzero(data["seq_id"] == s) for s in np.unique(data["seq_id"])]
        else:
            self.summary.note(f"{self.root}: no seq_id; read as windows of {WINDOW} frames")
            groups = [np.arange(i, min(i + WINDOW, n)) for i in range(0, n, WINDOW)]
        for g, idx in enumerate(groups):
            idx = idx[keep[idx]]
            if len(idx) == 0:
                continue
            clouds = data["point_clouds"][idx]
            raw = []
            for i, cloud in zip(idx, clouds):
                num = int(data["points_num"][i])
                if not 1 <= num <= NUM_POINTS:
                    raise InputError(f"{self.root}: points_num[{i}] = {num}; expected 1..{NUM_POINTS}")
                raw.append(self._unfix(cloud, num, i))
            ids = data["frame_id"][idx] if "frame_id" in data else idx
            s = CropSequence(
                source=self.name, source_id=f"{self.name}/{self.root.name}/{g}",
                frame_ids=[f"{self.root.name}/{i}" for i in idx], points=raw,
                timestamps=np.asarray(ids, dtype=np.float64) / FRAME_RATE_HZ,
                distance=horizontal_range(np.stack([0.5 * (p.min(0) + p.max(0)) for p in raw])),
                pose=data["pose"][idx], shape=data["shape"][idx], trans=data["trans"][idx],
                full_joints=data["full_joints"][idx], fixed_points=clouds)
            self.summary.keep(s)
            yield s

    def _unfix(self, cloud: np.ndarray, num: int, index: int) -> np.ndarray:
        """The raw points behind a fixed 512-point cloud, where the official rule allows it.

        Below 512 points the rule repeats each point ⌊512/n⌋ times in place, so every
        k-th row is an original point; at 512 or more it drew with replacement and the
        stored cloud is all that is left.
        """
        from common.layout import unfix_points

        if num >= len(cloud):
            return cloud
        raw = unfix_points(cloud, num)
        if raw is not None:
            return raw
        self.summary.warn("cloud does not follow the official 512-point rule; kept as stored",
                          f"{self.root}:{index}")
        return cloud
