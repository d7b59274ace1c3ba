"""KITTI object/tracking readers on fixtures written in the exact file formats.

Points are placed in box-local coordinates (known inside / outside) and mapped to
the velodyne frame by the box pose; labels are written in camera coordinates by
the forward transform of formats.md §1.4, so the reader must invert it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from common.errors import InputError
from realdata import reader_class
from realdata.boxes import CropOptions
from realdata.kitti import KittiFilters, KittiObject, KittiTracking, read_calib, read_tracking_labels

REFERENCE = Path("/work/shared/reference/kitti/object")
REFERENCE_TRACKING = Path("/work/shared/reference/kitti/tracking")
STRICT = CropOptions(margin=0.0, ground_eps=None)


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


# Velodyne (x fwd, y left, z up) → camera (x right, y down, z fwd), slightly tilted,
# with an offset; R0_rect a small rotation: a calibration with nothing trivial in it.
VELO_TO_CAM = np.hstack([_rot("x", 1.5) @ np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0.]]) @ _rot("z", 0.8),
                         np.array([[0.05], [-0.08], [-0.27]])])
R0 = _rot("y", 0.6) @ _rot("x", -0.4)


def _fmt(values) -> str:
    return " ".join(f"{v:.12e}" for v in np.ravel(values))


def write_calib(path: Path, tracking_keys: bool = False) -> None:
    P2 = np.array([[721.5, 0, 609.6, 44.9], [0, 721.5, 172.9, 0.2], [0, 0, 1, 0.003]])
    r0, tr = ("R_rect", "Tr_velo_cam") if tracking_keys else ("R0_rect:", "Tr_velo_to_cam:")
    imu = "Tr_imu_velo" if tracking_keys else "Tr_imu_to_velo:"
    lines = [f"P{i}: {_fmt(P2)}" for i in range(4)]
    lines += [f"{r0} {_fmt(R0)}", f"{tr} {_fmt(VELO_TO_CAM)}", f"{imu} {_fmt(np.eye(3, 4))}"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def label_fields(center, size, yaw, kind="Pedestrian", occluded=0, truncated=0.0,
                 bbox_h=120.0) -> str:
    """15 label fields for a velodyne box: bottom centre in rectified camera, ry = −yaw − π/2."""
    l, w, h = size
    T = np.eye(4)
    T[:3, :3] = R0
    T = T @ np.vstack([VELO_TO_CAM, [0, 0, 0, 1]])
    bottom = T @ np.array([center[0], center[1], center[2] - h / 2, 1.0])
    ry = -yaw - math.pi / 2
    return (f"{kind} {truncated} {occluded} 0.0 100.0 50.0 140.0 {50 + bbox_h} "
            f"{h} {w} {l} {bottom[0]:.9f} {bottom[1]:.9f} {bottom[2]:.9f} {ry:.9f}")


def box_points(center, size, yaw, local: np.ndarray) -> np.ndarray:
    """Box-local coordinates (fractions of the half sizes) → velodyne xyz."""
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return np.asarray(center) + (local * 0.5 * np.asarray(size)) @ R.T


def write_scan(path: Path, xyz: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = np.zeros((len(xyz), 4), "<f4")
    rec[:, :3] = xyz
    rec[:, 3] = 0.5
    rec.tofile(path)


def as_f32(xyz: np.ndarray) -> np.ndarray:
    return np.asarray(xyz, np.float32).astype(np.float64)


def sort_rows(a: np.ndarray) -> np.ndarray:
    return a[np.lexsort(a.T[::-1])]


CENTER = np.array([11.0, -3.0, -0.8])
SIZE = np.array([0.9, 0.6, 1.8])     # l, w, h
YAW = 0.7


def scene(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Velodyne points sorted by what a correct in-box test must do with them."""
    inside = rng.uniform(-0.97, 0.97, (150, 3))
    inside[:, 2] = rng.uniform(-0.9, 0.97, 150)           # clear of the ground cut
    # Just outside one face (fraction 1.03): out for the strict test, in with margin 0.1.
    near = rng.uniform(-0.9, 0.9, (60, 3))
    axis = rng.integers(0, 2, 60)                         # x or y face
    near[np.arange(60), axis] = rng.choice([-1.03, 1.03], 60)
    top = rng.uniform(-0.9, 0.9, (10, 3))
    top[:, 2] = 1.03
    # Inside the box's axis-aligned bounding box but outside the rotated box.
    corners = np.array([[1.6, 1.6, 0.0], [-1.6, -1.6, 0.0], [1.6, -1.6, 0.3], [-1.6, 1.6, -0.3]])
    # Near the floor: local z within 2 cm of the bottom (ground-removal candidates).
    floor = rng.uniform(-0.9, 0.9, (20, 3))
    floor[:, 2] = -1.0 + 2 * 0.02 / SIZE[2]
    far = rng.uniform(-30, 30, (300, 3))
    far = far[np.linalg.norm(far[:, :2] - CENTER[:2], axis=1) > 3]
    aabb = CENTER + np.array([[0.5, -0.45, 0.2]])
    half_aabb = np.abs(np.array([[math.cos(YAW), math.sin(YAW)], [math.sin(YAW), math.cos(YAW)]])) @ (SIZE[:2] / 2)
    assert np.all(np.abs(aabb[0, :2] - CENTER[:2]) < half_aabb)          # inside the axis-aligned hull
    assert np.any(np.abs(_local(aabb)[0, :2]) > 0.5 * SIZE[:2] + 0.1)    # outside the yawed box
    return {
        "inside": box_points(CENTER, SIZE, YAW, inside),
        "near": box_points(CENTER, SIZE, YAW, near),
        "top": box_points(CENTER, SIZE, YAW, top),
        "floor": box_points(CENTER, SIZE, YAW, floor),
        "corners": box_points(CENTER, SIZE, YAW, corners),
        "aabb": aabb,
        "far": far,
    }


def _local(p: np.ndarray) -> np.ndarray:
    c, s = math.cos(YAW), math.sin(YAW)
    d = p - CENTER
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)


def object_tree(tmp_path: Path, parts: dict[str, np.ndarray], extra_labels: tuple[str, ...] = ()) -> Path:
    root = tmp_path / "kitti"
    base = root / "training"
    write_calib(base / "calib" / "000007.txt")
    write_scan(base / "velodyne" / "000007.bin", np.concatenate(list(parts.values())))
    (base / "label_2").mkdir(parents=True)
    lines = [label_fields(CENTER, SIZE, YAW), *extra_labels,
             "DontCare -1 -1 -10 606.64 170.67 621.06 184.34 -1 -1 -1 -1000 -1000 -1000 -10"]
    (base / "label_2" / "000007.txt").write_text("\n".join(lines) + "\n")
    return root


def test_strict_crop_is_exactly_the_points_inside_the_rotated_box(tmp_path):
    parts = scene(np.random.default_rng(1))
    root = object_tree(tmp_path, parts)
    reader = KittiObject(root, crop=CropOptions(frame="sensor", margin=0.0, ground_eps=None))
    (seq,) = list(reader.sequences())
    want = as_f32(np.concatenate([parts["inside"], parts["floor"]]))
    np.testing.assert_allclose(sort_rows(seq.points[0]), sort_rows(want), atol=0)
    np.testing.assert_allclose(seq.center[0], CENTER, atol=1e-7)
    np.testing.assert_allclose(seq.distance, [math.hypot(*CENTER[:2])], atol=1e-7)
    assert seq.source_id == "kitti/000007/1" and not seq.has_labels


def test_margin_ground_removal_and_box_frame(tmp_path):
    parts = scene(np.random.default_rng(2))
    root = object_tree(tmp_path, parts)
    (seq,) = list(KittiObject(root, crop=CropOptions(frame="box", margin=0.1, ground_eps=0.05)).sequences())
    # Margin 0.1 m takes in the points 3 % outside the faces; ground removal drops the
    # points 2 cm above the bottom; the far corners stay out.
    want = as_f32(np.concatenate([parts["inside"], parts["near"], parts["top"]])) - CENTER
    np.testing.assert_allclose(sort_rows(seq.points[0]), sort_rows(want), atol=1e-6)


def test_tracking_calibration_spelling_gives_the_same_calibration(tmp_path):
    write_calib(tmp_path / "a.txt")
    write_calib(tmp_path / "b.txt", tracking_keys=True)
    a, b = read_calib(tmp_path / "a.txt"), read_calib(tmp_path / "b.txt")
    np.testing.assert_array_equal(a.velo_to_rect, b.velo_to_rect)
    expect = np.eye(4)
    expect[:3, :3] = R0
    np.testing.assert_allclose(a.velo_to_rect, expect @ np.vstack([VELO_TO_CAM, [0, 0, 0, 1]]), atol=1e-12)


def tracking_tree(tmp_path: Path, frames: range, missing_scan: int, rng) -> tuple[Path, dict]:
    """Sequence 0003: a pedestrian (track 4) walking along +x, a car, DontCare rows."""
    base = tmp_path / "tracking" / "training"
    write_calib(base / "calib" / "0003.txt", tracking_keys=True)
    rows, truth = [], {}
    for f in frames:
        c = CENTER + np.array([0.12 * f, 0.0, 0.0])
        inside = box_points(c, SIZE, YAW, rng.uniform(-0.95, 0.95, (40 + f, 3)))
        outside = box_points(c, SIZE, YAW, rng.uniform(1.1, 2.0, (30, 3)) * rng.choice([-1, 1], (30, 3)))
        if f != missing_scan:
            write_scan(base / "velodyne" / "0003" / f"{f:06d}.bin", np.concatenate([inside, outside]))
        truth[f] = as_f32(inside)
        rows.append(f"{f} 4 {label_fields(c, SIZE, YAW)}".replace("Pedestrian 0.0", "Pedestrian 0"))
        rows.append(f"{f} 9 {label_fields(c + [0, 8, 0], [4, 1.8, 1.5], 0.0, kind='Car')}")
        rows.append(f"{f} -1 DontCare -1 -1 -10.000000 714.16 182.66 762.68 198.19 "
                    f"-1000.000000 -1000.000000 -1000.000000 -10.000000 -1.000000 -1.000000 -1.000000")
    (base / "label_02").mkdir(parents=True)
    (base / "label_02" / "0003.txt").write_text("\n".join(rows) + "\n")
    return tmp_path / "tracking", truth


def test_tracks_become_10hz_sequences_cut_at_missing_frames(tmp_path):
    root, truth = tracking_tree(tmp_path, range(0, 7), missing_scan=3, rng=np.random.default_rng(3))
    reader = reader_class("kitti-tracking")(root, crop=CropOptions(frame="sensor", margin=0.0, ground_eps=None))
    seqs = list(reader.sequences())
    assert [s.frame_ids for s in seqs] == [["0003/000000/4", "0003/000001/4", "0003/000002/4"],
                                          ["0003/000004/4", "0003/000005/4", "0003/000006/4"]]
    np.testing.assert_allclose(seqs[1].timestamps, [0.4, 0.5, 0.6])
    for s in seqs:
        for fid, pts in zip(s.frame_ids, s.points):
            np.testing.assert_allclose(sort_rows(pts), sort_rows(truth[int(fid.split("/")[1])]), atol=0)
    assert reader.summary.skipped == {"missing velodyne scan": 1}
    assert reader.summary.kept_frames == 6


def test_min_length_and_min_points_filters_are_counted(tmp_path):
    root, _ = tracking_tree(tmp_path, range(0, 7), missing_scan=3, rng=np.random.default_rng(4))
    reader = KittiTracking(root, crop=CropOptions(margin=0.0, ground_eps=None, min_points=43, min_length=3))
    seqs = list(reader.sequences())
    # Frames 0–2 hold 40–42 points (dropped); 4–6 hold 44–46 (one run of 3).
    assert [len(s) for s in seqs] == [3]
    assert reader.summary.skipped["fewer than 43 points"] == 3


def test_difficulty_and_occlusion_filters(tmp_path):
    parts = scene(np.random.default_rng(5))
    other = np.array([18.0, 4.0, -0.8])
    extra = (label_fields(other, SIZE, 0.0, occluded=1, bbox_h=30.0),)   # moderate, partly occluded
    root = object_tree(tmp_path, {**parts, "other": box_points(other, SIZE, 0.0, np.zeros((5, 3)))}, extra)
    assert len(list(KittiObject(root, crop=STRICT).sequences())) == 2
    easy = KittiObject(root, crop=STRICT, filters=KittiFilters(difficulty="easy"))
    assert [s.source_id for s in easy.sequences()] == ["kitti/000007/1"]
    assert easy.summary.skipped == {"harder than easy": 1}
    occ = KittiObject(root, crop=STRICT, filters=KittiFilters(max_occlusion=0))
    assert len(list(occ.sequences())) == 1 and occ.summary.skipped == {"occlusion above 0": 1}


def test_empty_box_is_skipped_and_counted(tmp_path):
    parts = scene(np.random.default_rng(6))
    root = object_tree(tmp_path, parts, (label_fields([40.0, 20.0, -0.8], SIZE, 0.0),))
    reader = KittiObject(root, crop=STRICT)
    assert len(list(reader.sequences())) == 1
    assert reader.summary.skipped == {"no points in box": 1}
    assert reader.summary.examples["no points in box"][0].endswith("000007.txt:2")


def test_bad_input_names_the_file(tmp_path):
    parts = scene(np.random.default_rng(7))
    root = object_tree(tmp_path, parts)
    labels = root / "training" / "label_2" / "000007.txt"
    good = labels.read_text()
    labels.write_text(good + "Pedestrian 0 0 0.1 1 2 3 4 1.7 0.5\n")
    with pytest.raises(InputError, match=r"000007\.txt:3: expected 15 fields .* got 10"):
        list(KittiObject(root).sequences())
    labels.write_text(good)
    calib = root / "training" / "calib" / "000007.txt"
    calib.write_text("\n".join(l for l in calib.read_text().splitlines() if not l.startswith("Tr_velo")))
    with pytest.raises(InputError, match=r"000007\.txt: missing calibration key Tr_velo_to_cam or Tr_velo_cam"):
        list(KittiObject(root).sequences())
    calib.unlink()
    with pytest.raises(InputError, match=r"calib/000007\.txt: calibration file not found"):
        list(KittiObject(root).sequences())
    write_calib(calib)
    scan = root / "training" / "velodyne" / "000007.bin"
    scan.write_bytes(scan.read_bytes()[:-4])
    with pytest.raises(InputError, match="not a multiple of 16 B"):
        list(KittiObject(root).sequences())
    with pytest.raises(InputError, match="expected a label_2/ folder"):
        KittiObject(tmp_path / "nowhere").units()


@pytest.mark.skipif(not REFERENCE.is_dir(), reason="reference KITTI frames not available")
def test_reference_frames_strict_in_box_counts():
    """sensors.md §6.1: 377 points (000000, 8.93 m) and 70 points (000005, 24.82 m)."""
    seqs = {s.source_id.split("/")[1]: s for s in KittiObject(REFERENCE, crop=STRICT).sequences()}
    assert len(seqs["000000"].points[0]) == 377
    assert len(seqs["000005"].points[0]) == 70
    np.testing.assert_allclose(seqs["000000"].distance, [8.93], atol=0.005)
    np.testing.assert_allclose(seqs["000005"].center[0], [23.311, 8.522, -0.877], atol=0.001)


@pytest.mark.skipif(not REFERENCE_TRACKING.is_dir(), reason="reference KITTI tracking labels not available")
def test_reference_tracking_labels_and_original_calibration():
    """formats.md §2: 0012 has 1 pedestrian track (64 rows), 0017 has 9 (782 rows)."""
    for seq, tracks, rows in (("0012", 1, 64), ("0017", 9, 782)):
        peds = [l for l in read_tracking_labels(REFERENCE_TRACKING / "label_02" / f"{seq}.txt")
                if l.type == "Pedestrian"]
        assert len(peds) == rows and len({l.track_id for l in peds}) == tracks
    original = read_calib(REFERENCE_TRACKING / "calib_0016_original_tracking_format.txt")
    assert original.Tr_velo_to_cam[0, 1] == pytest.approx(-0.9999722)
    assert original.R0_rect[2, 2] == pytest.approx(0.9999556)
