"""The dataset layout: the contract between the simulator (and real-data converters)
and training.

One HDF5 file per split in the official LiDARCap layout (lidarcap.md §2): flat,
per-frame float64 datasets that the official `TemporalDataset` reads, with each
sequence padded to a multiple of T = 16 frames by repeating its last frame, as the
official dump does. Our extras live in further datasets the official reader ignores.
Files are written block by block (SplitWriter), so a split never has to fit in memory.
This module must stay importable without the ray caster.

Conventions (docs/conventions.md): `pose` and `trans` in the LiDAR frame with world
vertices = SMPL(pose, β) + trans, so the pelvis sits at J0(β) + trans; `full_joints`
are J_regressor @ SMPL(pose, β = 0) vertices without trans (the pelvis near J0(0)).

Per-point labels, one per row of `point_clouds` (padding copies carry the value of the
point they copy, `fix_points_index`):
- `body_label`: the SMPL part 0..23 of the point: the argmax joint of the summed skinning
  weights of the hit triangle's three vertices (`motions.parts.triangle_parts`);
  -1 = unknown (real data, and any return not on a person).
- `boundary_label`: 1 where the return's beam footprint straddled the silhouette (some of
  its sub-rays hit the person and some missed it or hit a surface farther than the noise
  model's mix distance: the footprint-mixing edge test of simulate/noise.py), else 0.
  Real data, where this is unknown, carry ones: the official reader multiplies the points
  by this label (`use_boundary`), and ones leave them unchanged.
"""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path
from typing import Iterable, Iterator, Mapping, Sequence

import h5py
import numpy as np

from common.atomic import atomic_path
from common.errors import InputError

NUM_POINTS = 512
SEQ_LEN = 16

# key → per-frame shape; all stored as float64 like the official dump.
OFFICIAL_KEYS: dict[str, tuple[int, ...]] = {
    "pose": (72,),
    "shape": (10,),
    "trans": (3,),
    "point_clouds": (NUM_POINTS, 3),
    "points_num": (),
    "full_joints": (24, 3),
}
# Per-frame extras with fixed shapes; optional.
EXTRA_KEYS: dict[str, tuple[tuple[int, ...], str]] = {
    "seq_id": ((), "int64"),
    "frame_id": ((), "int64"),
    "is_pad": ((), "bool"),
    "distance": ((), "float64"),
    "sensor_height": ((), "float64"),
    "has_labels": ((), "bool"),
    "keypoints": ((24, 3), "float64"),
    "keypoints_mask": ((24,), "bool"),
    "imu_acc": ((17, 3), "float64"),
    "imu_gyro": ((17, 3), "float64"),
    # Per point of point_clouds, in its row order (the padding copies carry their point's
    # value); float64 like the official dump. Definitions: docs/conventions.md.
    "body_label": ((NUM_POINTS,), "float64"),
    "boundary_label": ((NUM_POINTS,), "float64"),
    # The frame's sensor, in a file of several (a sensor mixture): an index into the JSON
    # list in the file attribute `sensors` (SENSORS_ATTR), one record per drawn sensor and
    # settings (simulate.sensor_mix.SensorDraw.record). Absent: one sensor, the `sensor` attribute.
    "sensor_id": ((), "int64"),
}
SENSORS_ATTR = "sensors"
# Variable-length per-frame arrays, stored flat with row offsets: `<key>` (M, ...) and
# `<key>_offsets` (N + 1,). Frame i owns rows offsets[i]:offsets[i+1].
RAGGED_KEYS: dict[str, tuple[tuple[int, ...], str]] = {
    "raw_points": ((3,), "float64"),
    "raw_ring": ((), "int32"),
    # Firing column of each crop point (the ray's index in the frame for a pattern sensor);
    # with raw_ring, where the point lies on the sensor's angular grid (train.beam_emulation).
    "raw_column": ((), "int32"),
    "raw_time": ((), "float64"),
    "raw_intensity": ((), "float32"),
    "raw_label": ((), "int32"),   # geometry id of each crop point (0 = the subject)
}


class Ragged(Sequence):
    """n per-frame arrays held as the split files store them: one flat (M, ...) array and
    n + 1 row offsets from 0 to M. Frame i is `flat[offsets[i]:offsets[i + 1]]` (a view).

    Chunks, padding and the split writer pass a sequence's crops in this form: as lists of
    per-frame arrays they were split into ~1,500 views per sequence and joined again, 15 %
    of the assembly's time.
    """

    def __init__(self, flat: np.ndarray, offsets: np.ndarray):
        self.flat = flat
        self.offsets = offsets

    @classmethod
    def from_rows(cls, rows: Iterable[np.ndarray], shape: tuple[int, ...], dtype, what: str) -> "Ragged":
        """Per-frame arrays, each reshaped to rows of `shape` in `dtype`; InputError naming
        `what` for one that does not fit."""
        arrays, size = [], int(np.prod(shape))
        for i, r in enumerate(rows):
            r = np.asarray(r, dtype=dtype)
            if r.size % size:
                raise InputError(f"{what}: frame {i} has {r.size} values, not rows of shape {shape}")
            arrays.append(r.reshape((-1,) + shape))
        offsets = np.zeros(len(arrays) + 1, np.int64)
        np.cumsum([len(r) for r in arrays], out=offsets[1:])
        flat = np.concatenate(arrays) if arrays else np.zeros((0,) + shape, dtype)
        return cls(flat, offsets)

    @classmethod
    def join(cls, parts: Sequence["Ragged"]) -> "Ragged":
        """The frames of `parts`, in order."""
        if len(parts) == 1:
            return parts[0]
        starts = np.cumsum([0] + [len(p.flat) for p in parts[:-1]])
        offsets = np.concatenate([np.zeros(1, np.int64)] + [p.offsets[1:] + s for p, s in zip(parts, starts)])
        return cls(np.concatenate([p.flat for p in parts]), offsets)

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def __getitem__(self, i: int) -> np.ndarray:
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"Ragged frames are indexed by one integer, not {type(i).__name__}")
        i = range(len(self))[i]
        return self.flat[self.offsets[i]:self.offsets[i + 1]]

    def __iter__(self) -> Iterator[np.ndarray]:
        off = self.offsets.tolist()
        return (self.flat[a:b] for a, b in zip(off[:-1], off[1:]))

    def lengths(self) -> np.ndarray:
        """(n,) rows per frame."""
        return np.diff(self.offsets)

    def take(self, frames: np.ndarray) -> "Ragged":
        """Frames `frames` (indices, repeats allowed) in that order, as one gather."""
        frames = np.asarray(frames, dtype=np.int64)
        sizes = self.lengths()[frames]
        offsets = np.zeros(len(frames) + 1, np.int64)
        np.cumsum(sizes, out=offsets[1:])
        rows = np.repeat(self.offsets[frames] - offsets[:-1], sizes) + np.arange(offsets[-1])
        return Ragged(self.flat[rows], offsets)


# A sequence name becomes a folder of the release layout (labels/3d/*/<name>/) and a line
# of train.txt: one path component of letters, digits, '_' and '-', never '.' or '..'.
SEQUENCE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


def check_sequence_name(name: object, where: str) -> str:
    """`name` if it is a valid sequence name; else InputError naming `where` (the file and field)."""
    if not isinstance(name, str) or not SEQUENCE_NAME.fullmatch(name):
        raise InputError(f"{where}: expected a sequence name of up to 64 letters, digits, '_' or '-' "
                         f"(one path component), got {name!r}")
    return name


def fix_points_index(k: int, rng: np.random.Generator, n: int = NUM_POINTS) -> np.ndarray:
    """Row indices (n,) into a frame's k points under the official 512-point rule
    (lidarcap.md §2.1): fewer than n points are repeated element-wise ⌊n/k⌋ times and
    topped up with the first rows of that repeated array; more are sampled uniformly
    with replacement. Per-point labels follow their points through the same indices."""
    if k <= 0:
        raise InputError("fix_points_num: a frame has no points; expected at least one")
    if k < n:
        rep = np.repeat(np.arange(k), n // k)
        return np.concatenate([rep, rep[: n - len(rep)]])
    return rng.choice(k, n, replace=True)


def fix_points_num(points: np.ndarray, rng: np.random.Generator, n: int = NUM_POINTS) -> np.ndarray:
    """The frame's points fixed to n rows by `fix_points_index`, NaN rows dropped first."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    points = points[~np.isnan(points).any(axis=1)]
    return points[fix_points_index(len(points), rng, n)]


def unfix_points(cloud: np.ndarray, num: int) -> np.ndarray | None:
    """The raw points behind a fixed cloud, where the rule allows recovering them.

    Below n points every ⌊n/k⌋-th row is an original point; the result is checked by
    re-applying the rule. At n or more points the rule sampled with replacement and
    nothing can be recovered: returns None then, or when `cloud` does not follow the rule.
    """
    cloud = np.asarray(cloud)
    num = int(num)
    if num <= 0 or num >= len(cloud):
        return None
    raw = cloud[: num * (len(cloud) // num): len(cloud) // num]
    return raw if np.array_equal(fix_points_num(raw, np.random.default_rng(0), len(cloud)), cloud) else None


def frame_points(cloud: np.ndarray, num: int) -> np.ndarray:
    """A frame's points for display and scoring: the raw ones where recoverable, else the cloud."""
    if int(num) == 0:
        return cloud[:0]
    raw = unfix_points(cloud, num)
    return cloud if raw is None else raw


def pad_to_windows(n_frames: int, seq_len: int = SEQ_LEN) -> np.ndarray:
    """Frame indices of one sequence padded to a multiple of seq_len by repeating its last frame."""
    if n_frames <= 0:
        raise InputError("pad_to_windows: a sequence has no frames")
    total = -(-n_frames // seq_len) * seq_len
    return np.minimum(np.arange(total), n_frames - 1)


# Chunk size of the resizable datasets. Small, so that a small file carries little slack
# (each dataset's last chunk is stored whole); whole-dataset reads were as fast as with
# 1 MiB chunks (8000 frames of point_clouds). The chunk shape depends on nothing but the
# row shape, so the same blocks give the same bytes.
CHUNK_BYTES = 1 << 16
# SplitWriter buffers appended blocks up to this size (about 750 frames of the official
# keys and the crops) and writes them in one piece. Assembling 32 sequences of 250 frames
# took 0.100 ms of CPU per frame writing each sequence alone, 0.076 ms with this and the
# crops kept flat (Ragged).
FLUSH_BYTES = 16 << 20


# The values a per-point label may take (stored as float64, like the official dump).
LABEL_VALUES: dict[str, tuple[int, int, str]] = {
    "body_label": (-1, 23, "an SMPL part 0..23 or -1 (unknown)"),
    "boundary_label": (0, 1, "0 or 1"),
}
UNKNOWN_PART = -1


def check_rows(name: str, arr: np.ndarray, shape: tuple[int, ...], n: int | None, where: str, first: int = 0) -> None:
    """InputError naming `where` and the first bad frame unless `arr` has rows of `shape`
    (n of them, if given), finite values, and for a label only the values it allows."""
    if arr.shape[1:] != shape or (n is not None and arr.shape[0] != n):
        want = ("N",) + shape if n is None else (n,) + shape
        raise InputError(f"{where}: dataset '{name}': expected shape {want}, got {arr.shape}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr.reshape(len(arr), -1)))[0, 0])
        raise InputError(f"{where}: dataset '{name}': NaN or inf at frame {first + bad}")
    if name in LABEL_VALUES and arr.size:
        lo, hi, what = LABEL_VALUES[name]
        flat = arr.reshape(len(arr), -1)
        wrong = (flat < lo) | (flat > hi) | (flat != np.round(flat))
        if wrong.any():
            frame, col = (int(i) for i in np.argwhere(wrong)[0])
            raise InputError(f"{where}: dataset '{name}': value {float(flat[frame, col])!r} at frame {first + frame}, "
                             f"point {col}; expected {what}")


class SplitWriter:
    """Write one split file block by block, atomically.

    Use as a context manager; each `append` adds the rows of one block (e.g. one padded
    sequence) to every dataset, buffered up to FLUSH_BYTES. On a clean exit the attributes in `attrs` (which may be
    changed until then) are written and the file is renamed into place; on an exception
    nothing appears at `path`. Every block must hold the same datasets as the first.
    """

    def __init__(self, path: str | Path, attrs: Mapping[str, object] | None = None):
        self.path = Path(path)
        self.attrs: dict[str, object] = dict(attrs or {})
        self.rows = 0
        self._keys: tuple[frozenset[str], frozenset[str]] | None = None
        self._atomic: contextlib.AbstractContextManager[Path] | None = None
        self._h5: h5py.File | None = None
        self._ds: dict[str, h5py.Dataset] = {}
        self._pending: list[tuple[dict[str, np.ndarray], dict[str, Ragged]]] = []
        self._pending_bytes = 0

    def __enter__(self) -> SplitWriter:
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        try:
            # A chunk cache of two chunks per dataset holds the chunk a block ends in. HDF5's
            # default (1 MiB per dataset) made the resident memory grow by ~70 MB over 150
            # appended blocks of 256 frames; with this, by ~5 MB (measured).
            self._h5 = h5py.File(tmp, "w", rdcc_nbytes=2 * CHUNK_BYTES)
        except BaseException as err:
            self._atomic.__exit__(type(err), err, err.__traceback__)
            raise
        return self

    def __exit__(self, *exc) -> bool:
        atomic, self._atomic = self._atomic, None
        err = exc[1]
        if err is None:
            try:
                if self._keys is None:
                    raise InputError(f"{self.path}: no frames were written")
                self._flush()
                for k, v in self.attrs.items():
                    self._h5.attrs[k] = v
                self._h5.close()
            except BaseException as e:
                err = e
        if err is None:
            self._h5 = None
            self._ds.clear()
            return atomic.__exit__(None, None, None)
        # Before the datasets are let go: dropping the last reference to one flushes it.
        self._discard()
        self._ds.clear()
        self._pending.clear()
        # atomic_path removes the temporary file and raises `err` again (or the same error
        # naming self.path); returning False re-raises an error of the `with` block.
        atomic.__exit__(type(err), err, err.__traceback__)
        if err is not exc[1]:
            raise err
        return False

    def _discard(self) -> None:
        """Close a file that is being thrown away, whatever state a failed write left it in.

        After a failed write (a full disk) HDF5 still holds dirty data that it tries to
        write again when the file is closed; that fails too, leaves the file half-closed and
        the interpreter then crashes at exit (segfault, measured). Pointing the file's
        descriptor at a file in memory first lets the close succeed; the file is deleted
        anyway. (Not /dev/null: HDF5 sets the file's length on close, which /dev/null refuses.)
        """
        h5, self._h5 = self._h5, None
        if h5 is None or not h5.id.valid:
            return
        with (os.fdopen(os.memfd_create("discarded.hdf5"), "wb") if hasattr(os, "memfd_create")
              else tempfile.TemporaryFile()) as sink:
            os.dup2(sink.fileno(), h5.id.get_vfd_handle())
            h5.close()

    def append(self, frames: Mapping[str, np.ndarray],
               ragged: Mapping[str, Ragged | Iterable[np.ndarray]] | None = None) -> None:
        """Add one block: every official key with n rows, optional EXTRA_KEYS, and
        RAGGED_KEYS names mapped to n per-frame arrays (a `Ragged` or any iterable).

        Blocks are copied, checked and buffered; they reach the file FLUSH_BYTES at a time
        (and at the end), so the file's bytes depend on the blocks alone."""
        if self._h5 is None:
            raise RuntimeError("SplitWriter.append outside its `with` block")
        where = str(self.path)
        missing = [k for k in OFFICIAL_KEYS if k not in frames]
        if missing:
            raise InputError(f"{where}: missing dataset(s) {missing}")
        n = len(frames["pose"])
        unknown = set(frames) - set(OFFICIAL_KEYS) - set(EXTRA_KEYS)
        if unknown:
            raise InputError(f"{where}: unknown dataset(s) {sorted(unknown)}; expected "
                             f"{sorted(OFFICIAL_KEYS) + sorted(EXTRA_KEYS)}")
        # The whole block is checked before any of it is written.
        block: dict[str, np.ndarray] = {}
        for key, shape in OFFICIAL_KEYS.items():
            block[key] = np.array(frames[key], dtype=np.float64)
            check_rows(key, block[key], shape, n, where, self.rows)
        for key, arr in frames.items():
            if key in EXTRA_KEYS:
                shape, dtype = EXTRA_KEYS[key]
                block[key] = np.array(arr, dtype=dtype)
                check_rows(key, block[key], shape, n, where, self.rows)
        flat: dict[str, Ragged] = {}
        for key, rows in (ragged or {}).items():
            if key not in RAGGED_KEYS:
                raise InputError(f"{where}: unknown ragged dataset '{key}'; expected {sorted(RAGGED_KEYS)}")
            shape, dtype = RAGGED_KEYS[key]
            what = f"{where}: ragged dataset '{key}'"
            if isinstance(rows, Ragged):
                if rows.flat.shape[1:] != shape:
                    raise InputError(f"{what}: expected rows of shape {shape}, got {rows.flat.shape[1:]}")
                rows = Ragged(np.array(rows.flat, dtype=dtype), rows.offsets.copy())
            else:
                rows = Ragged.from_rows(rows, shape, dtype, what)
            if len(rows) != n:
                raise InputError(f"{what}: {len(rows)} frames, expected {n}")
            flat[key] = rows
        keys = (frozenset(block), frozenset(flat))
        if self._keys is None:
            self._create(block, flat)
            self._keys = keys
        elif keys != self._keys:
            raise InputError(f"{where}: a block with datasets {sorted(keys[0])} and ragged {sorted(keys[1])} "
                             f"after frames {self.rows}; the first block had {sorted(self._keys[0])} "
                             f"and ragged {sorted(self._keys[1])}")
        self._pending.append((block, flat))
        self._pending_bytes += sum(a.nbytes for a in block.values()) + sum(
            r.flat.nbytes + r.offsets.nbytes for r in flat.values())
        self.rows += n
        if self._pending_bytes >= FLUSH_BYTES:
            self._flush()

    def _flush(self) -> None:
        """Write the buffered blocks, each dataset in one piece: per h5py call, resizing and
        writing cost ~0.3 ms whatever the size, as much as the assembly's other work."""
        blocks, self._pending, self._pending_bytes = self._pending, [], 0
        if not blocks:
            return
        for key in blocks[0][0]:
            self._extend(key, np.concatenate([b[key] for b, _ in blocks]))
        for key in blocks[0][1]:
            rows = Ragged.join([f[key] for _, f in blocks])
            start = self._ds[key].shape[0]
            self._extend(key, rows.flat)
            self._extend(f"{key}_offsets", rows.offsets[1:] + start)

    def _create(self, block: Mapping[str, np.ndarray], flat: Mapping[str, Ragged]) -> None:
        def make(key: str, shape: tuple[int, ...], dtype: np.dtype, data=None) -> None:
            chunk = max(1, CHUNK_BYTES // (np.dtype(dtype).itemsize * int(np.prod(shape))))
            self._ds[key] = self._h5.create_dataset(
                key, data=data, shape=None if data is not None else (0,) + shape, dtype=dtype,
                maxshape=(None,) + shape, chunks=(chunk,) + shape, track_times=False)
        for key, arr in block.items():
            make(key, arr.shape[1:], arr.dtype)
        for key, rows in flat.items():
            make(key, rows.flat.shape[1:], rows.flat.dtype)
            make(f"{key}_offsets", (), np.int64, np.zeros(1, np.int64))

    def _extend(self, key: str, arr: np.ndarray) -> None:
        if len(arr):
            ds = self._ds[key]
            ds.resize(ds.shape[0] + len(arr), axis=0)
            ds[-len(arr):] = arr


def write_split(path: str | Path, frames: Mapping[str, np.ndarray],
                ragged: Mapping[str, Ragged | Iterable[np.ndarray]] | None = None,
                attrs: Mapping[str, object] | None = None) -> Path:
    """Write one split file atomically, in one block (see SplitWriter).

    `frames` must hold every official key with N rows; extras from EXTRA_KEYS are
    optional. `ragged` maps RAGGED_KEYS names to N per-frame arrays (a `Ragged` or any
    iterable).
    """
    with SplitWriter(path, attrs) as writer:
        writer.append(frames, ragged)
    return writer.path


def read_split(path: str | Path, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """Read and validate datasets of one split (all official keys by default).

    Ragged keys come back as a `Ragged` of per-frame arrays. Raises InputError for a
    missing, corrupt or short file, a missing key, a wrong shape or NaN/inf.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: dataset file not found")
    keys = list(OFFICIAL_KEYS) if keys is None else list(keys)
    try:
        h5 = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"{path}: not a readable HDF5 file ({exc})") from None
    out: dict[str, np.ndarray] = {}
    with h5:
        if "pose" not in h5:
            raise InputError(f"{path}: dataset 'pose' is missing; not a LiDARCap split file")
        n = _dataset(h5, "pose", path).shape[0]
        for key in keys:
            if key not in h5:
                raise InputError(f"{path}: dataset '{key}' is missing")
            try:
                if key in RAGGED_KEYS:
                    flat = _dataset(h5, key, path)[()]
                    off = _dataset(h5, f"{key}_offsets", path)[()]
                    if (off.dtype.kind not in "iu" or len(off) != n + 1 or off[0] != 0 or off[-1] != len(flat)
                            or np.any(np.diff(off) < 0)):
                        raise InputError(f"{path}: dataset '{key}_offsets': expected {n + 1} non-decreasing "
                                         f"integer offsets from 0 to {len(flat)}")
                    out[key] = Ragged(flat, off.astype(np.int64, copy=False))
                    continue
                arr = _dataset(h5, key, path)[()]
            except (OSError, KeyError) as exc:
                raise InputError(f"{path}: dataset '{key}' is unreadable ({exc}); truncated file?") from None
            shape = OFFICIAL_KEYS.get(key, EXTRA_KEYS.get(key, (None,))[0])
            if shape is not None:
                check_rows(key, arr, shape, n, str(path))
            out[key] = arr
    return out


def _dataset(h5: h5py.File, key: str, path: Path) -> h5py.Dataset:
    # A group or a scalar under an official name has no frame axis to check against.
    obj = h5[key]
    if not isinstance(obj, h5py.Dataset):
        raise InputError(f"{path}: '{key}': expected a dataset, found a {type(obj).__name__.lower()}")
    if obj.ndim == 0 or obj.dtype.kind not in "biuf":
        raise InputError(f"{path}: dataset '{key}': expected numbers with one row per frame, "
                         f"got shape {obj.shape} of dtype {obj.dtype}")
    return obj


def split_keys(path: str | Path) -> set[str]:
    """The names a split file holds (empty for a missing or unreadable file: read_split names
    those)."""
    try:
        with h5py.File(path, "r") as h5:
            return set(h5.keys())
    except OSError:
        return set()


def frame_sensors(path: str | Path) -> tuple[np.ndarray, list[dict]]:
    """(sensor index per frame, the sensors' records) of a split file, to group frames by
    sensor: a mixture's `sensor_id` and `sensors` attribute, or for a file of one sensor
    all zeros and one record naming its `sensor` attribute."""
    import json

    attrs = split_attrs(path)
    if SENSORS_ATTR not in attrs:
        n = len(read_split(path, ["pose"])["pose"])
        return np.zeros(n, dtype=np.int64), [{"sensor": str(attrs.get("sensor", "unknown"))}]
    try:
        records = json.loads(attrs[SENSORS_ATTR])
    except (TypeError, ValueError):
        records = None
    if not isinstance(records, list) or not all(isinstance(r, dict) for r in records):
        raise InputError(f"{path}: attribute '{SENSORS_ATTR}': expected a JSON list of sensor records")
    ids = read_split(path, ["sensor_id"])["sensor_id"].astype(np.int64)
    if len(ids) and (ids.min() < 0 or ids.max() >= len(records)):
        raise InputError(f"{path}: dataset 'sensor_id': expected indices 0..{len(records) - 1} into "
                         f"attribute '{SENSORS_ATTR}', got {int(ids.min())}..{int(ids.max())}")
    return ids, records


def split_attrs(path: str | Path) -> dict[str, object]:
    with h5py.File(path, "r") as h5:
        return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
