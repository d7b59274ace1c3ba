"""KITTI object and tracking data → pedestrian crops (formats.md §1–2).

Boxes are moved into the velodyne frame as OpenPCDet does
(`boxes3d_kitti_camera_to_lidar`): centre = (R0_rect · Tr_velo_to_cam)⁻¹ · bottom
centre, lifted by h/2; size (l, w, h); heading yaw = −rotation_y − π/2.
Object frames give one-frame sequences; tracking tracks give 10 Hz sequences,
cut wherever a frame is missing or filtered out.
"""

from __future__ import annotations

import dataclasses
import math
from collections import defaultdict
from pathlib import Path
from typing import Iterator

import numpy as np

from common.errors import InputError
from realdata.boxes import MAX_PERSON_BOX_SIDE_M, CropOptions, check_box, crop, horizontal_range
from realdata.records import CropSequence, Reader, Summary, contiguous_runs

FRAME_RATE_HZ = 10.0
# The HDL-64E sits 1.73 m above the road on the KITTI car (level mount).
SENSOR_HEIGHT_M = 1.73

# Accepted spellings: object files (with colon) and original tracking files (no colon).
_CALIB_KEYS = {
    "R0_rect": ("R0_rect", "R_rect"),
    "Tr_velo_to_cam": ("Tr_velo_to_cam", "Tr_velo_cam"),
}
_CALIB_SIZES = {"R0_rect": 9, "Tr_velo_to_cam": 12, "P2": 12}

# KITTI object benchmark levels: (min 2D box height px, max occlusion, max truncation).
DIFFICULTY_LEVELS = {"easy": (40.0, 0, 0.15), "moderate": (25.0, 1, 0.30), "hard": (25.0, 2, 0.50)}
_LEVEL_ORDER = ("easy", "moderate", "hard")
# Tracking labels give truncation as a level 0/1/2, not a fraction. Level k is read
# as the bound of the k-th difficulty (an approximation: the devkits do not define it).
_TRACKING_TRUNCATION = {0: 0.0, 1: 0.30, 2: 0.50}
# Largest side a cropped box may have: persons are bounded tightly (boxes.py), the other
# classes (cars to trams) by a bound far above any road vehicle.
_PERSON_CLASSES = ("Pedestrian", "Person_sitting", "Cyclist")
_MAX_VEHICLE_SIDE_M = 50.0
# Rotation parts of real calibrations are orthonormal to ~1e-7.
_ROTATION_TOL = 1e-3


@dataclasses.dataclass(frozen=True)
class KittiCalib:
    R0_rect: np.ndarray          # (3, 3)
    Tr_velo_to_cam: np.ndarray   # (3, 4)
    P2: np.ndarray | None        # (3, 4), for image overlays

    @property
    def velo_to_rect(self) -> np.ndarray:
        """4×4 T_velo→rect = R0_rect(4×4) · Tr_velo_to_cam(4×4)."""
        r0 = np.eye(4)
        r0[:3, :3] = self.R0_rect
        tr = np.eye(4)
        tr[:3, :] = self.Tr_velo_to_cam
        return r0 @ tr


@dataclasses.dataclass(frozen=True)
class KittiLabel:
    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox: tuple[float, float, float, float]
    h: float
    w: float
    l: float
    location: tuple[float, float, float]   # bottom-face centre, rectified camera frame
    rotation_y: float
    line: int
    frame: int = -1
    track_id: int = -1

    def velo_box(self, calib: KittiCalib) -> tuple[np.ndarray, np.ndarray, float]:
        """(centre, size (l, w, h), yaw) in the velodyne frame."""
        c = np.linalg.solve(calib.velo_to_rect, np.array([*self.location, 1.0]))[:3]
        c[2] += 0.5 * self.h
        return c, np.array([self.l, self.w, self.h]), -self.rotation_y - 0.5 * math.pi

    def difficulty(self, tracking: bool = False) -> str | None:
        """The easiest KITTI level the object satisfies, or None (below 'hard')."""
        trunc = _TRACKING_TRUNCATION.get(int(self.truncated), math.inf) if tracking else self.truncated
        height = self.bbox[3] - self.bbox[1]
        for name in _LEVEL_ORDER:
            min_h, max_occ, max_trunc = DIFFICULTY_LEVELS[name]
            if height >= min_h and self.occluded <= max_occ and trunc <= max_trunc:
                return name
        return None


@dataclasses.dataclass
class KittiFilters:
    """Which labelled objects become crops."""

    classes: tuple[str, ...] = ("Pedestrian",)
    difficulty: str = "all"        # keep objects at this level or easier; 'all' keeps every one
    max_occlusion: int = 3

    def __post_init__(self) -> None:
        if self.difficulty != "all" and self.difficulty not in DIFFICULTY_LEVELS:
            raise InputError(f"difficulty: {self.difficulty!r} is not allowed; "
                             f"expected one of {['all', *_LEVEL_ORDER]}")
        if not 0 <= self.max_occlusion <= 3:
            raise InputError(f"max_occlusion: {self.max_occlusion} is out of range; expected 0..3")

    def reject(self, label: KittiLabel, tracking: bool) -> str | None:
        """The skip reason for a label of a wanted class, or None to keep it."""
        if label.occluded > self.max_occlusion:
            return f"occlusion above {self.max_occlusion}"
        if self.difficulty != "all":
            level = label.difficulty(tracking)
            if level is None or _LEVEL_ORDER.index(level) > _LEVEL_ORDER.index(self.difficulty):
                return f"harder than {self.difficulty}"
        return None


def read_calib(path: str | Path) -> KittiCalib:
    """Parse an object (`R0_rect:`) or tracking (`R_rect`) calibration file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: calibration file not found")
    found: dict[str, np.ndarray] = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        tokens = line.split()
        if not tokens:
            continue
        key = tokens[0].rstrip(":")
        canon = next((c for c, names in _CALIB_KEYS.items() if key in names), key)
        if canon not in _CALIB_SIZES:
            continue
        try:
            values = np.array([float(t) for t in tokens[1:]])
        except ValueError:
            raise InputError(f"{path}:{lineno}: key {key}: expected numbers, got {line.strip()!r}") from None
        if values.size != _CALIB_SIZES[canon]:
            raise InputError(f"{path}:{lineno}: key {key}: expected {_CALIB_SIZES[canon]} numbers, "
                             f"got {values.size}")
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}:{lineno}: key {key}: contains NaN or inf")
        found[canon] = values
        if canon in _CALIB_KEYS:
            _check_rotation(values.reshape(3, -1)[:, :3], f"{path}:{lineno}: key {key}")
    for canon, names in _CALIB_KEYS.items():
        if canon not in found:
            raise InputError(f"{path}: missing calibration key {' or '.join(names)}")
    return KittiCalib(R0_rect=found["R0_rect"].reshape(3, 3),
                      Tr_velo_to_cam=found["Tr_velo_to_cam"].reshape(3, 4),
                      P2=found["P2"].reshape(3, 4) if "P2" in found else None)


def _check_rotation(R: np.ndarray, where: str) -> None:
    """Boxes go from camera to velodyne through the inverse: a singular or scaled
    matrix would move them anywhere, or fail outright."""
    det = float(np.linalg.det(R))
    if det <= 0 or np.abs(R @ R.T - np.eye(3)).max() > _ROTATION_TOL:
        kind = "singular" if abs(det) < 1e-9 else "not a rotation"
        raise InputError(f"{where}: the 3x3 rotation part is {kind} (determinant {det:.6g}); "
                         "expected an orthonormal rotation with determinant 1")


_LABEL_FIELDS = ("truncated", "occluded", "alpha", "bbox left", "bbox top", "bbox right", "bbox bottom",
                 "height", "width", "length", "location x", "location y", "location z", "rotation_y")


def _label_from_fields(f: list[str], path: Path, lineno: int, frame: int = -1,
                       track_id: int = -1, max_truncation: float = 1.0) -> KittiLabel:
    """One label row; DontCare rows hold -1 (and -1000, -10) placeholders, which pass."""
    try:
        nums = [float(x) for x in f[1:15]]
    except ValueError:
        raise InputError(f"{path}:{lineno}: expected numeric label fields after the type, "
                         f"got {' '.join(f[1:15])!r}") from None
    bad = next((name for name, v in zip(_LABEL_FIELDS, nums) if not math.isfinite(v)), None)
    if bad is not None:
        raise InputError(f"{path}:{lineno}: field '{bad}' is NaN or inf")
    if nums[1] not in (-1, 0, 1, 2, 3):
        raise InputError(f"{path}:{lineno}: field 'occluded' is {f[2]}; expected 0, 1, 2, 3 (or -1)")
    if not -1 <= nums[0] <= max_truncation:
        raise InputError(f"{path}:{lineno}: field 'truncated' is {f[1]}; expected a value in "
                         f"[0, {max_truncation:g}] (or -1)")
    return KittiLabel(type=f[0], truncated=nums[0], occluded=int(nums[1]), alpha=nums[2],
                      bbox=tuple(nums[3:7]), h=nums[7], w=nums[8], l=nums[9],
                      location=tuple(nums[10:13]), rotation_y=nums[13], line=lineno,
                      frame=frame, track_id=track_id)


def read_object_labels(path: str | Path) -> list[KittiLabel]:
    """`label_2/NNNNNN.txt`: 15 fields per row (16 with a score)."""
    path = Path(path)
    return [_label_from_fields(f, path, lineno) for lineno, f in _label_rows(path, 15, "object")]


def _label_rows(path: Path, fields: int, kind: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of each non-blank row, which must hold `fields` fields (one more
    with a score)."""
    for lineno, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        f = line.split()
        if not f:
            continue
        if len(f) not in (fields, fields + 1):
            raise InputError(f"{path}:{lineno}: expected {fields} fields ({fields + 1} with score) per "
                             f"{kind} label, got {len(f)}")
        yield lineno, f


def read_tracking_labels(path: str | Path) -> list[KittiLabel]:
    """`label_02/SSSS.txt`: `frame track_id` + the 15 object fields (a score makes 18)."""
    path = Path(path)
    labels = []
    for lineno, f in _label_rows(path, 17, "tracking"):
        try:
            frame, track_id = int(f[0]), int(f[1])
        except ValueError:
            raise InputError(f"{path}:{lineno}: expected integer frame and track_id, "
                             f"got {f[0]!r} {f[1]!r}") from None
        # Tracking labels give truncation as a level 0/1/2 rather than a fraction.
        labels.append(_label_from_fields(f[2:], path, lineno, frame, track_id, max_truncation=2))
    return labels


def read_velodyne(path: str | Path) -> np.ndarray:
    """`velodyne/*.bin`: float32 (N, 4) x, y, z, reflectance."""
    path = Path(path)
    raw = np.fromfile(path, dtype="<f4")
    if raw.size % 4:
        raise InputError(f"{path}: size {raw.size * 4} B is not a multiple of 16 B "
                         f"(float32 x, y, z, reflectance records)")
    points = raw.reshape(-1, 4)
    bad = ~np.all(np.isfinite(points), axis=1)
    if np.any(bad):
        raise InputError(f"{path}: {int(bad.sum())} of {len(points)} records hold NaN or inf "
                         f"(first: record {int(np.argmax(bad))})")
    return points


def _data_dir(root: Path, split: str, marker: str) -> Path:
    for cand in (root, root / split):
        if (cand / marker).is_dir():
            return cand
    raise InputError(f"{root}: expected a {marker}/ folder in it or in {root / split}")


@dataclasses.dataclass
class _Crop:
    frame: int
    row: int
    points: np.ndarray
    center: np.ndarray


class _KittiBase(Reader):
    tracking = False

    def __init__(self, root: str | Path, split: str = "training", crop: CropOptions | None = None,
                 filters: KittiFilters | None = None) -> None:
        self.root = Path(root)
        self.split = split
        self.crop = crop or CropOptions()
        self.points_frame = self.crop.frame
        self.filters = filters or KittiFilters()
        self.summary = Summary()

    def _crop_frame(self, labels: list[KittiLabel], calib: KittiCalib, scan_path: Path,
                    item: str) -> list[tuple[KittiLabel, _Crop]]:
        """Crops for the wanted labels of one frame; rejected ones are counted as skipped."""
        wanted = []
        for lab in labels:
            if lab.type not in self.filters.classes:
                continue
            reason = self.filters.reject(lab, self.tracking)
            if reason:
                self.summary.skip(reason, f"{item}:{lab.line}")
            else:
                wanted.append(lab)
        if not wanted:
            return []
        if not scan_path.is_file():
            for lab in wanted:
                self.summary.skip("missing velodyne scan", f"{scan_path} (label {item}:{lab.line})")
            return []
        scan = read_velodyne(scan_path)
        out = []
        for lab in wanted:
            center, size, yaw = lab.velo_box(calib)
            check_box(center, size, yaw, f"{item}:{lab.line}: {lab.type}",
                      MAX_PERSON_BOX_SIDE_M if lab.type in _PERSON_CLASSES else _MAX_VEHICLE_SIDE_M)
            pts = crop(scan, center, size, yaw, self.crop)
            if len(pts) == 0:
                self.summary.skip("no points in box", f"{item}:{lab.line}")
            elif len(pts) < self.crop.min_points:
                self.summary.skip(f"fewer than {self.crop.min_points} points", f"{item}:{lab.line}")
            else:
                out.append((lab, _Crop(lab.frame, lab.line, pts, center)))
        return out

    def _sequence(self, source_id: str, frame_ids: list[str], crops: list[_Crop],
                  times: np.ndarray) -> CropSequence:
        centers = np.stack([c.center for c in crops])
        return CropSequence(source=self.name, source_id=source_id, frame_ids=frame_ids,
                            points=[c.points for c in crops], timestamps=times,
                            distance=horizontal_range(centers), center=centers,
                            sensor_height=SENSOR_HEIGHT_M)


class KittiObject(_KittiBase):
    """Object-detection data: `velodyne/`, `label_2/`, `calib/` under ROOT or ROOT/SPLIT."""

    name = "kitti"
    UNIT_FRAMES = 256   # label files per resumable unit

    def _frames(self) -> list[str]:
        base = _data_dir(self.root, self.split, "label_2")
        return sorted(p.stem for p in (base / "label_2").glob("*.txt") if p.is_file())

    def units(self) -> list[str]:
        stems = self._frames()
        chunks = [stems[i:i + self.UNIT_FRAMES] for i in range(0, len(stems), self.UNIT_FRAMES)]
        return [f"{c[0]}-{c[-1]}" for c in chunks]

    def unit_sequences(self, unit: str) -> Iterator[CropSequence]:
        """Crops of the label files whose names lie in the unit's range `first-last`."""
        base = _data_dir(self.root, self.split, "label_2")
        first, last = unit.split("-")
        for frame in (f for f in self._frames() if first <= f <= last):
            label_path = base / "label_2" / f"{frame}.txt"
            labels = read_object_labels(label_path)
            if not any(lab.type in self.filters.classes for lab in labels):
                continue
            calib = read_calib(base / "calib" / f"{frame}.txt")
            for lab, c in self._crop_frame(labels, calib, base / "velodyne" / f"{frame}.bin",
                                           str(label_path)):
                seq = self._sequence(f"{self.name}/{frame}/{lab.line}", [f"{frame}/{lab.line}"],
                                     [c], np.zeros(1))
                self.summary.keep(seq)
                yield seq


class KittiTracking(_KittiBase):
    """Tracking data: `velodyne/SSSS/NNNNNN.bin`, `label_02/SSSS.txt`, `calib/SSSS.txt`."""

    name = "kitti-tracking"
    tracking = True

    def __init__(self, root: str | Path, split: str = "training", crop: CropOptions | None = None,
                 filters: KittiFilters | None = None, sequences: tuple[str, ...] = ()) -> None:
        super().__init__(root, split, crop, filters)
        bad = [s for s in sequences if not str(s).isdigit()]
        if bad:
            raise InputError(f"sequences: {bad}: expected tracking sequence numbers such as 0012 or 12")
        self.only = {f"{int(s):04d}" for s in sequences}

    def units(self) -> list[str]:
        base = _data_dir(self.root, self.split, "label_02")
        return [p.stem for p in sorted((base / "label_02").glob("*.txt"))
                if p.is_file() and (not self.only or p.stem in self.only)]

    def unit_sequences(self, unit: str) -> Iterator[CropSequence]:
        base = _data_dir(self.root, self.split, "label_02")
        label_path = base / "label_02" / f"{unit}.txt"
        labels = read_tracking_labels(label_path)
        if not any(lab.type in self.filters.classes for lab in labels):
            return
        calib = read_calib(base / "calib" / f"{unit}.txt")
        by_frame: dict[int, list[KittiLabel]] = defaultdict(list)
        for lab in labels:
            by_frame[lab.frame].append(lab)
        tracks: dict[int, list[_Crop]] = defaultdict(list)
        for frame in sorted(by_frame):
            scan = base / "velodyne" / unit / f"{frame:06d}.bin"
            for lab, c in self._crop_frame(by_frame[frame], calib, scan, str(label_path)):
                tracks[lab.track_id].append(c)
        for track_id in sorted(tracks):
            crops = tracks[track_id]
            for run in contiguous_runs([c.frame for c in crops]):
                part = crops[run]
                item = f"{unit}/track{track_id}/{part[0].frame:06d}"
                if len(part) < self.crop.min_length:
                    self.summary.skip(f"track run shorter than {self.crop.min_length} frames",
                                      item, len(part))
                    continue
                frames = np.array([c.frame for c in part])
                seq = self._sequence(f"{self.name}/{item}",
                                     [f"{unit}/{f:06d}/{track_id}" for f in frames],
                                     part, frames / FRAME_RATE_HZ)
                self.summary.keep(seq)
                yield seq
