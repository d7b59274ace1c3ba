"""Waymo Open Dataset v2 (parquet) → pedestrian crops, with 3D keypoints as labels.

Range images become points without TensorFlow (formats.md §4). Pedestrian boxes
(`lidar_box`, type 2) cut crops out of the points of the chosen lasers and
returns; `laser_object_id` links them into 10 Hz sequences, cut where a frame
is missing. `lidar_hkp` keypoints are placed at SMPL joint slots
(`WAYMO_TO_SMPL`).

Frames: boxes and keypoints are in the frame's vehicle frame. The "sensor"
output frame keeps the vehicle axes and moves the origin to the TOP LiDAR
(translation only: the TOP extrinsic is rotated ~148° about z, which would put
+x behind the car); "box" subtracts the box centre.

Keypoint → SMPL joint mapping is an approximation: Waymo joints are "where bones
meet, inside the body" chosen by annotators; Waymo hips are the hip joints on
the pelvis sides, SMPL joints 1/2 are regressed femur heads (similar but not the
same points), and HEAD_CENTER stands in for SMPL 15 (head, which sits lower,
near the skull base). NOSE and FOREHEAD have no SMPL joint and are dropped; SMPL
joints without a Waymo counterpart (pelvis, spine, neck, collars, feet, hands)
are left unmasked.
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from pathlib import Path
from typing import Iterator

import numpy as np

from common.errors import InputError
from realdata.boxes import CropOptions, check_box, horizontal_range, in_box_mask, transform_points
from realdata.records import CropSequence, Reader, Summary, contiguous_runs

FRAME_RATE_HZ = 10.0
PEDESTRIAN = 2
LASER_NAMES = {"TOP": 1, "FRONT": 2, "SIDE_LEFT": 3, "SIDE_RIGHT": 4, "REAR": 5}
TOP = LASER_NAMES["TOP"]

# Waymo KeypointType → SMPL joint index.
WAYMO_TO_SMPL = {
    5: 16, 13: 17,     # shoulders
    6: 18, 14: 19,     # elbows
    7: 20, 15: 21,     # wrists
    8: 1, 16: 2,       # hips (approximate, see module docstring)
    9: 4, 17: 5,       # knees
    10: 7, 18: 8,      # ankles
    20: 15,            # head centre → head (approximate)
}

SEG = "key.segment_context_name"
TS = "key.frame_timestamp_micros"
LASER = "key.laser_name"
OBJ = "key.laser_object_id"
_L = "[LiDARComponent]."
_C = "[LiDARCalibrationComponent]."
_B = "[LiDARBoxComponent]."
_K = "[LiDARHumanKeypointsComponent].lidar_keypoints[*]."
_P = "[LiDARPoseComponent]."
_V = "[VehiclePoseComponent].world_from_vehicle.transform"

CALIB_COLUMNS = [LASER, _C + "extrinsic.transform", _C + "beam_inclination.min",
                 _C + "beam_inclination.max", _C + "beam_inclination.values"]
BOX_COLUMNS = [TS, OBJ, _B + "box.center.x", _B + "box.center.y", _B + "box.center.z",
               _B + "box.size.x", _B + "box.size.y", _B + "box.size.z", _B + "box.heading", _B + "type"]
BOX_DIFFICULTY = _B + "difficulty_level.detection"
HKP_COLUMNS = [TS, OBJ, _K + "type", _K + "keypoint_3d.location_m.x", _K + "keypoint_3d.location_m.y",
               _K + "keypoint_3d.location_m.z"]
POSE_COLUMNS = [TS, LASER, _P + "range_image_return1.values", _P + "range_image_return1.shape"]
VEHICLE_POSE_COLUMNS = [TS, _V]


def lidar_columns(ret: int) -> list[str]:
    return [_L + f"range_image_return{ret}.values", _L + f"range_image_return{ret}.shape"]


# ---------------------------------------------------------------- range images

def beam_inclinations(values: np.ndarray | None, lo: float, hi: float, height: int) -> np.ndarray:
    """Ascending beam inclinations (rad): the calibrated ones, or uniform between min and max."""
    if values is not None and len(values):
        values = np.asarray(values, dtype=np.float64)
        if len(values) != height:
            raise InputError(f"beam_inclination.values: {len(values)} values for a range image "
                             f"of {height} rows")
        return values
    return lo + (np.arange(height) + 0.5) / height * (hi - lo)


def apply_pixel_poses(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """R·p + t per point, pose (N, 6) = roll, pitch, yaw, x, y, z; R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    roll, pitch, yaw = (pose[:, i].astype(np.float64) for i in range(3))
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    # Rx(roll) first, then Ry(pitch), then Rz(yaw), written out to avoid (N, 3, 3) temporaries.
    y1, z1 = cr * y - sr * z, sr * y + cr * z
    x2, z2 = cp * x + sp * z1, -sp * x + cp * z1
    x3, y3 = cy * x2 - sy * y1, sy * x2 + cy * y1
    return np.stack([x3, y3, z2], axis=1) + pose[:, 3:6]


def range_image_to_points(range_image: np.ndarray, extrinsic: np.ndarray, inclinations: np.ndarray,
                          pixel_pose: np.ndarray | None = None,
                          frame_pose: np.ndarray | None = None) -> np.ndarray:
    """Points (M, 3) in the vehicle frame from an (H, W, C) range image (channel 0 = range).

    `inclinations` ascending (H,); `extrinsic` 4×4 vehicle ← lidar. With
    `pixel_pose` (H, W, 6) and `frame_pose` (world ← vehicle) each pixel is moved
    through the world frame into the frame's vehicle pose (rolling-shutter and
    ego-motion compensation). Pixels with range ≤ 0 carry no return and are dropped.
    """
    H, W = range_image.shape[:2]
    rng = range_image[..., 0]
    rows, cols = np.nonzero(rng > 0)
    r = rng[rows, cols].astype(np.float64)
    incl = np.asarray(inclinations, dtype=np.float64)[::-1]          # row 0 = highest beam
    az_corr = np.arctan2(extrinsic[1, 0], extrinsic[0, 0])
    az = (2.0 * (W - np.arange(W) - 0.5) / W - 1.0) * np.pi - az_corr
    # Trigonometry per row and per column, gathered per pixel.
    rc = r * np.cos(incl)[rows]
    p = np.stack([rc * np.cos(az)[cols], rc * np.sin(az)[cols], r * np.sin(incl)[rows]], axis=1)
    p = transform_points(p, extrinsic[:3, :3], extrinsic[:3, 3])
    if pixel_pose is not None:
        if pixel_pose.shape[:2] != (H, W):
            raise InputError(f"range image pose: shape {pixel_pose.shape} does not match range image {(H, W)}")
        p = apply_pixel_poses(p, pixel_pose[rows, cols])
        if frame_pose is not None:
            inv = np.linalg.inv(frame_pose)
            p = transform_points(p, inv[:3, :3], inv[:3, 3])
    return p


# ---------------------------------------------------------------- parquet access

def _require_columns(path: Path, names: list[str], required: list[str]) -> None:
    missing = [c for c in required if c not in names]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing}")


def _open(path: Path, required: list[str]):
    import pyarrow.parquet as pq
    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:   # pyarrow raises several types for a damaged file
        raise InputError(f"{path}: not a readable parquet file ({exc})") from None
    _require_columns(path, pf.schema_arrow.names, required)
    return pf


def _read(path: Path, required: list[str], optional: tuple[str, ...] = (), filters=None):
    import pyarrow.parquet as pq
    pf = _open(path, required)
    cols = required + [c for c in optional if c in pf.schema_arrow.names]
    if filters is None:
        return pf.read(columns=cols)
    return pq.read_table(path, columns=cols, filters=filters)


def _laser_ids(column) -> np.ndarray:
    """`key.laser_name` as int ids; some files store the enum name as a string."""
    values = column.to_pylist()
    out = []
    for v in values:
        if isinstance(v, str):
            if v not in LASER_NAMES:
                raise InputError(f"key.laser_name: unknown laser {v!r}; expected one of {list(LASER_NAMES)}")
            out.append(LASER_NAMES[v])
        else:
            out.append(int(v))
    return np.array(out, dtype=np.int64)


def _lists(column) -> list[np.ndarray]:
    """A list or fixed-size-list column as one numpy array per row (null → empty)."""
    import pyarrow as pa
    arr = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    empty = np.zeros(0)
    valid = (np.ones(len(arr), bool) if not arr.null_count
             else ~arr.is_null().to_numpy(zero_copy_only=False))
    if pa.types.is_fixed_size_list(arr.type):
        n = arr.type.list_size
        # `.values` ignores the array's slice offset; cut this array's rows out of it.
        flat = arr.values.to_numpy(zero_copy_only=False)[arr.offset * n:(arr.offset + len(arr)) * n]
        rows = flat.reshape(len(arr), n)
        return [rows[i] if valid[i] else empty for i in range(len(arr))]
    off = arr.offsets.to_numpy()
    flat = arr.values.to_numpy(zero_copy_only=False)
    return [flat[off[i]:off[i + 1]] if valid[i] else empty for i in range(len(arr))]


def _column(table, name: str) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def _range_image(values: np.ndarray, shape: np.ndarray, where: str) -> np.ndarray | None:
    if len(shape) == 0 or len(values) == 0:
        return None
    shape = tuple(int(s) for s in shape)
    if len(shape) != 3 or int(np.prod(shape)) != len(values):
        raise InputError(f"{where}: range image shape {shape} does not match {len(values)} values")
    return np.asarray(values, dtype=np.float64).reshape(shape)


@dataclasses.dataclass
class _Laser:
    extrinsic: np.ndarray
    values: np.ndarray | None
    lo: float
    hi: float


@dataclasses.dataclass
class _Box:
    ts: int
    obj: str
    center: np.ndarray
    size: np.ndarray
    heading: float
    pieces: list[np.ndarray] = dataclasses.field(default_factory=list)


class WaymoV2(Reader):
    """Waymo v2 parquet components under ROOT/<tag>/ or ROOT/SPLIT/<tag>/."""

    name = "waymo"

    def __init__(self, root: str | Path, split: str = "training", crop: CropOptions | None = None,
                 lasers: tuple[str, ...] = tuple(LASER_NAMES), returns: tuple[int, ...] = (1, 2),
                 pose_compensation: bool = True, max_difficulty: int = 2,
                 segments: tuple[str, ...] = ()) -> None:
        self.root = Path(root)
        self.split = split
        self.crop = crop or CropOptions()
        self.points_frame = self.crop.frame
        unknown = [l for l in lasers if l not in LASER_NAMES]
        if unknown or not lasers:
            raise InputError(f"lasers: {list(lasers)}: expected names from {list(LASER_NAMES)}")
        if not returns or any(r not in (1, 2) for r in returns):
            raise InputError(f"returns: {list(returns)}: expected 1 and/or 2")
        if max_difficulty not in (1, 2):
            raise InputError(f"max_difficulty: {max_difficulty}: expected 1 or 2")
        self.lasers = {LASER_NAMES[l] for l in lasers}
        self.returns = tuple(returns)
        self.pose_compensation = pose_compensation
        self.max_difficulty = max_difficulty
        self.segments = set(segments)
        self.summary = Summary()

    def _base(self) -> Path:
        for cand in (self.root, self.root / self.split):
            if (cand / "lidar").is_dir():
                return cand
        raise InputError(f"{self.root}: expected a lidar/ component folder in it or in {self.root / self.split}")

    def units(self) -> list[str]:
        return [p.stem for p in sorted((self._base() / "lidar").glob("*.parquet"))
                if not self.segments or p.stem in self.segments]

    def unit_sequences(self, unit: str) -> Iterator[CropSequence]:
        yield from self._segment(self._base(), unit)

    # ------------------------------------------------------------ one segment

    def _calibration(self, path: Path) -> dict[int, _Laser]:
        t = _read(path, CALIB_COLUMNS)
        out = {}
        lasers = _laser_ids(t.column(LASER))
        ext = _lists(t.column(CALIB_COLUMNS[1]))
        values = _lists(t.column(CALIB_COLUMNS[4]))
        lo, hi = _column(t, CALIB_COLUMNS[2]), _column(t, CALIB_COLUMNS[3])
        for i, laser in enumerate(lasers):
            if len(ext[i]) != 16:
                raise InputError(f"{path}: {CALIB_COLUMNS[1]}: expected 16 values for laser {laser}, "
                                 f"got {len(ext[i])}")
            out[int(laser)] = _Laser(np.asarray(ext[i], dtype=np.float64).reshape(4, 4),
                                     values[i] if len(values[i]) else None, float(lo[i]), float(hi[i]))
        return out

    def _boxes(self, path: Path) -> list[_Box]:
        t = _read(path, BOX_COLUMNS, (BOX_DIFFICULTY,))
        kind = _column(t, _B + "type").astype(np.int64)
        ts = _column(t, TS).astype(np.int64)
        obj = t.column(OBJ).to_pylist()
        cols = [_column(t, c).astype(np.float64) for c in BOX_COLUMNS[2:9]]
        diff = (_column(t, BOX_DIFFICULTY).astype(np.int64) if BOX_DIFFICULTY in t.column_names
                else np.zeros(len(kind), np.int64))
        boxes = []
        for i in np.flatnonzero(kind == PEDESTRIAN):
            item = f"{path.stem}/{ts[i]}/{obj[i]}"
            if diff[i] > self.max_difficulty:
                self.summary.skip(f"detection difficulty above {self.max_difficulty}", item)
                continue
            box = _Box(int(ts[i]), str(obj[i]), np.array([c[i] for c in cols[:3]]),
                       np.array([c[i] for c in cols[3:6]]), float(cols[6][i]))
            check_box(box.center, box.size, box.heading, f"{path}: row {i} (pedestrian {obj[i]})")
            boxes.append(box)
        return boxes

    def _keypoints(self, path: Path) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
        t = _read(path, HKP_COLUMNS)
        ts = _column(t, TS).astype(np.int64)
        obj = t.column(OBJ).to_pylist()
        types = _lists(t.column(HKP_COLUMNS[2]))
        xyz = [_lists(t.column(c)) for c in HKP_COLUMNS[3:6]]
        out = {}
        for i in range(len(ts)):
            n = len(types[i])
            if any(len(x[i]) != n for x in xyz):
                raise InputError(f"{path}: row {i}: keypoint type and location lists differ in length")
            kp = np.zeros((24, 3))
            mask = np.zeros(24, bool)
            for j, k in enumerate(types[i]):
                slot = WAYMO_TO_SMPL.get(int(k))
                if slot is not None:
                    kp[slot] = [xyz[0][i][j], xyz[1][i][j], xyz[2][i][j]]
                    mask[slot] = True
            out[(int(ts[i]), str(obj[i]))] = (kp, mask)
        return out

    def _frame_poses(self, path: Path) -> dict[int, np.ndarray]:
        t = _read(path, VEHICLE_POSE_COLUMNS)
        mats = _lists(t.column(_V))
        return {int(ts): np.asarray(m, dtype=np.float64).reshape(4, 4)
                for ts, m in zip(_column(t, TS), mats)}

    def _pixel_poses(self, path: Path, timestamps: list[int]) -> dict[int, np.ndarray]:
        t = _read(path, POSE_COLUMNS, filters=[(TS, "in", timestamps)])
        lasers = _laser_ids(t.column(LASER))
        vals, shapes = _lists(t.column(POSE_COLUMNS[2])), _lists(t.column(POSE_COLUMNS[3]))
        out = {}
        for ts, laser, v, s in zip(_column(t, TS), lasers, vals, shapes):
            img = _range_image(v, s, f"{path}: {POSE_COLUMNS[2]}")
            if laser == TOP and img is not None:
                out[int(ts)] = img
        return out

    def _segment(self, base: Path, segment: str) -> Iterator[CropSequence]:
        def component(tag: str) -> Path:
            return base / tag / f"{segment}.parquet"

        for tag in ("lidar_calibration", "lidar_box"):
            if not component(tag).is_file():
                raise InputError(f"{component(tag)}: component file not found (needed for {segment})")
        calib = self._calibration(component("lidar_calibration"))
        boxes = self._boxes(component("lidar_box"))
        if not boxes:
            return
        by_ts: dict[int, list[_Box]] = defaultdict(list)
        for b in boxes:
            by_ts[b.ts].append(b)

        compensate = self.pose_compensation and TOP in self.lasers
        if compensate and not (component("lidar_pose").is_file() and component("vehicle_pose").is_file()):
            self.summary.note(f"{segment}: no lidar_pose/vehicle_pose; TOP points not motion-compensated")
            compensate = False

        all_ts = self._cut_crops(component, calib, by_ts, compensate)
        top = calib.get(TOP)
        origin = top.extrinsic[:3, 3].copy() if top is not None else np.zeros(3)
        if top is None:
            self.summary.note(f"{segment}: no TOP calibration; sensor frame = vehicle frame")
        hkp = self._keypoints(component("lidar_hkp")) if component("lidar_hkp").is_file() else {}
        if not hkp:
            self.summary.note(f"{segment}: no lidar_hkp keypoints")
        frame_index = {t: k for k, t in enumerate(all_ts)}
        yield from self._tracks(segment, boxes, origin, hkp, frame_index)

    def _cut_crops(self, component, calib: dict[int, _Laser], by_ts: dict[int, list[_Box]],
                   compensate: bool) -> list[int]:
        """Convert the wanted range images batch by batch and add their in-box points to
        the boxes; returns the segment's frame timestamps."""
        frame_poses = self._frame_poses(component("vehicle_pose")) if compensate else {}
        lidar_path = component("lidar")
        ret_cols = [c for r in self.returns for c in lidar_columns(r)]
        pf = _open(lidar_path, [TS, LASER] + ret_cols)
        all_ts = sorted(set(int(t) for t in pf.read(columns=[TS]).column(TS).to_pylist()))
        for batch in pf.iter_batches(batch_size=8, columns=[TS, LASER] + ret_cols):
            ts_col = batch.column(TS).to_numpy().astype(np.int64)
            lasers = _laser_ids(batch.column(LASER))
            rows = [i for i in range(len(ts_col)) if ts_col[i] in by_ts and lasers[i] in self.lasers]
            if not rows:
                continue
            need_pose = sorted({int(ts_col[i]) for i in rows if lasers[i] == TOP}) if compensate else []
            pixel_poses = self._pixel_poses(component("lidar_pose"), need_pose) if need_pose else {}
            images = {r: (_lists(batch.column(lidar_columns(r)[0])), _lists(batch.column(lidar_columns(r)[1])))
                      for r in self.returns}
            for i in rows:
                ts, laser = int(ts_col[i]), int(lasers[i])
                if laser not in calib:
                    raise InputError(f"{component('lidar_calibration')}: no calibration for laser {laser}")
                cal = calib[laser]
                pose = frame = None
                if laser == TOP and compensate:
                    pose, frame = pixel_poses.get(ts), frame_poses.get(ts)
                    if pose is None or frame is None:
                        self.summary.warn("TOP scan without range image pose or vehicle pose, "
                                          "used uncompensated", f"{lidar_path.stem}/{ts}")
                        pose = frame = None
                for r in self.returns:
                    img = _range_image(images[r][0][i], images[r][1][i], f"{lidar_path}: return {r}")
                    if img is None:
                        continue
                    incl = beam_inclinations(cal.values, cal.lo, cal.hi, img.shape[0])
                    pts = range_image_to_points(img, cal.extrinsic, incl, pose, frame)
                    for b in by_ts[ts]:
                        b.pieces.append(pts[in_box_mask(pts, b.center, b.size, b.heading,
                                                        self.crop.margin, self.crop.ground_eps)])
        return all_ts

    def _tracks(self, segment: str, boxes: list[_Box], origin: np.ndarray,
                hkp: dict, frame_index: dict[int, int]) -> Iterator[CropSequence]:
        tracks: dict[str, list[tuple[_Box, np.ndarray]]] = defaultdict(list)
        for b in boxes:
            item = f"{segment}/{b.ts}/{b.obj}"
            if b.ts not in frame_index:
                self.summary.skip("box timestamp has no lidar frame", item)
                continue
            pts = np.concatenate(b.pieces) if b.pieces else np.zeros((0, 3))
            if len(pts) == 0:
                self.summary.skip("no points in box", item)
            elif len(pts) < self.crop.min_points:
                self.summary.skip(f"fewer than {self.crop.min_points} points", item)
            else:
                tracks[b.obj].append((b, pts))
        for obj in sorted(tracks):
            track = sorted(tracks[obj], key=lambda bp: bp[0].ts)
            for run in contiguous_runs([frame_index[b.ts] for b, _ in track]):
                part = track[run]
                item = f"{segment}/{obj}/{part[0][0].ts}"
                if len(part) < self.crop.min_length:
                    self.summary.skip(f"track run shorter than {self.crop.min_length} frames", item, len(part))
                    continue
                yield self._sequence(segment, obj, part, origin, hkp)

    def _sequence(self, segment: str, obj: str, part: list[tuple[_Box, np.ndarray]],
                  origin: np.ndarray, hkp: dict) -> CropSequence:
        centers = np.stack([b.center for b, _ in part])
        shift = centers if self.crop.frame == "box" else np.broadcast_to(origin, centers.shape)
        points = [pts - s for (_, pts), s in zip(part, shift)]
        seq = CropSequence(
            source=self.name, source_id=f"{self.name}/{segment}/{obj}/{part[0][0].ts}",
            frame_ids=[f"{segment}/{b.ts}/{obj}" for b, _ in part], points=points,
            timestamps=np.array([b.ts for b, _ in part], dtype=np.float64) * 1e-6,
            distance=horizontal_range(centers - origin), center=centers - origin,
            sensor_height=float(origin[2]))
        labels = [hkp.get((b.ts, obj)) for b, _ in part]
        if any(lab is not None for lab in labels):
            kp = np.zeros((len(part), 24, 3))
            mask = np.zeros((len(part), 24), bool)
            for t, lab in enumerate(labels):
                if lab is not None:
                    kp[t] = np.where(lab[1][:, None], lab[0] - shift[t], 0.0)
                    mask[t] = lab[1]
            seq.keypoints, seq.keypoints_mask = kp, mask
        self.summary.keep(seq)
        return seq
