"""Waymo v2 reader on parquet files written in the component schema of formats.md §3.

Range images are built from known points with the inverse mapping of formats.md §4
(points → sensor frame → nearest beam row, azimuth column); the reader must give
back, for every filled pixel, a point at the same range on that pixel's ray.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from common.errors import InputError
from realdata.boxes import CropOptions
from realdata.waymo import WAYMO_TO_SMPL, WaymoV2, beam_inclinations, range_image_to_points

SEG = "1234_000_000"
T0 = 1_600_000_000_000_000
REFERENCE_CALIB = Path("/work/shared/reference/waymo/pvps_frame_laser_calibrations.json")


def extrinsic(yaw_deg: float, t, tilt_deg: float = 0.3) -> np.ndarray:
    E = np.eye(4)
    E[:3, :3] = Rotation.from_euler("ZYX", [yaw_deg, tilt_deg, -0.2], degrees=True).as_matrix()
    E[:3, 3] = t
    return E


TOP_E = extrinsic(147.9, [1.43, 0.0, 2.184])
FRONT_E = extrinsic(0.5, [4.07, 0.0, 0.689])
TOP_HW = (64, 2650)
FRONT_HW = (200, 600)
# Non-uniform ascending TOP beams (denser near the horizon, like the real unit).
TOP_INCL = np.deg2rad(-17.6 + 20.1 * (np.linspace(0, 1, 64) ** 0.8))
FRONT_RANGE = (-math.pi / 2, math.pi / 6)


def build_range_image(points_vehicle: np.ndarray, E: np.ndarray, incl: np.ndarray,
                      W: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse mapping: (H, W, 4) image (range −1 where empty), indices of the points
    kept (the first one per pixel) and their pixels."""
    H = len(incl)
    inv = np.linalg.inv(E)
    p = points_vehicle @ inv[:3, :3].T + inv[:3, 3]
    r = np.linalg.norm(p, axis=1)
    elev = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))
    rows_desc = incl[::-1]                                         # row 0 = highest beam
    row = np.argmin(np.abs(rows_desc[None, :] - elev[:, None]), axis=1)
    az = np.arctan2(p[:, 1], p[:, 0])
    az_corr = math.atan2(E[1, 0], E[0, 0])
    col = np.round(W - 0.5 - (az + az_corr + math.pi) / (2 * math.pi) * W).astype(int) % W
    img = np.full((H, W, 4), -1.0, np.float32)
    _, first = np.unique(row * W + col, return_index=True)         # one return per pixel
    img[row[first], col[first], 0] = r[first]
    img[row[first], col[first], 1:] = 0.0
    return img, first, np.stack([row[first], col[first]], 1)


def pixel_angles(W: int, E: np.ndarray, incl: np.ndarray, pix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sensor-frame (azimuth, elevation) of pixel centres, solving the inverse mapping for az."""
    az_corr = math.atan2(E[1, 0], E[0, 0])
    az = (W - 0.5 - pix[:, 1]) * 2 * math.pi / W - math.pi - az_corr
    return az, incl[::-1][pix[:, 0]]


def to_sensor(p: np.ndarray, E: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(E)
    return p @ inv[:3, :3].T + inv[:3, 3]


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("calibrated", [True, False])
def test_range_image_round_trip(calibrated):
    rng = np.random.default_rng(0)
    E, (H, W) = (TOP_E, TOP_HW) if calibrated else (FRONT_E, FRONT_HW)
    incl = TOP_INCL if calibrated else beam_inclinations(None, *FRONT_RANGE, H)
    if not calibrated:    # the uniform rule of formats.md §4 step 1
        np.testing.assert_allclose(incl[[0, -1]], FRONT_RANGE[0] + np.array([0.5, H - 0.5]) / H
                                   * (FRONT_RANGE[1] - FRONT_RANGE[0]))
    d = rng.normal(size=(20000, 3))
    el = rng.uniform(incl[0] + 0.002, incl[-1] - 0.002, len(d))
    az = rng.uniform(-math.pi, math.pi, len(d))
    r = rng.uniform(2.0, 60.0, len(d))
    sensor = np.stack([r * np.cos(az) * np.cos(el), r * np.sin(az) * np.cos(el), r * np.sin(el)], 1)
    vehicle = sensor @ E[:3, :3].T + E[:3, 3]
    img, first, pix = build_range_image(vehicle, E, incl, W)
    kept = vehicle[first]
    got = range_image_to_points(img, E, incl)
    assert len(got) == len(kept) == int((img[..., 0] > 0).sum())
    # Output is row-major over the filled pixels; order the truth the same way.
    order = np.lexsort((pix[:, 1], pix[:, 0]))
    kept, pix = kept[order], pix[order]
    s = to_sensor(got, E)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), np.linalg.norm(to_sensor(kept, E), axis=1), rtol=1e-6)
    want_az, want_el = pixel_angles(W, E, incl, pix)
    np.testing.assert_allclose(np.arctan2(s[:, 2], np.hypot(s[:, 0], s[:, 1])), want_el, atol=1e-9)
    np.testing.assert_allclose(wrap(np.arctan2(s[:, 1], s[:, 0]) - want_az), 0.0, atol=1e-9)
    # And the point is where it was, up to half a pixel in each angle.
    spacing = np.max(np.diff(incl))
    bound = np.linalg.norm(to_sensor(kept, E), axis=1) * math.hypot(math.pi / W, spacing / 2) * 1.01
    assert np.all(np.linalg.norm(got - kept, axis=1) <= bound + 1e-6)


def test_column_half_width_lies_along_vehicle_x_for_an_unrotated_sensor():
    E = np.eye(4)
    W = 8
    img = np.full((1, W, 4), -1.0)
    img[0, W // 2, 0] = 5.0          # formats.md §4: column W/2 ≈ +x
    img[0, 0, 0] = 5.0               # column 0 ≈ rear
    p = range_image_to_points(img, E, np.array([0.0]))
    np.testing.assert_allclose(p[1], [5 * math.cos(math.pi / W), -5 * math.sin(math.pi / W), 0], atol=1e-12)
    np.testing.assert_allclose(p[0], [-5 * math.cos(math.pi / W), 5 * math.sin(math.pi / W), 0], atol=1e-12)


def test_pixel_pose_compensation_matches_explicit_transforms():
    rng = np.random.default_rng(1)
    H, W = 8, 40
    img = np.where(rng.random((H, W, 1)) < 0.7, rng.uniform(3, 30, (H, W, 1)), -1.0)
    img = np.concatenate([img, np.zeros((H, W, 3))], axis=-1)
    incl = np.linspace(-0.3, 0.05, H)
    pose = np.concatenate([rng.normal(0, 0.05, (H, W, 3)), rng.normal(0, 2.0, (H, W, 3))], axis=-1)
    frame = np.eye(4)
    frame[:3, :3] = Rotation.from_euler("z", 0.4).as_matrix()
    frame[:3, 3] = [10.0, -3.0, 0.5]
    plain = range_image_to_points(img, TOP_E, incl)
    got = range_image_to_points(img, TOP_E, incl, pose, frame)
    valid = img[..., 0] > 0
    rpy = pose[valid]
    R = Rotation.from_euler("ZYX", rpy[:, [2, 1, 0]]).as_matrix()      # Rz(yaw)·Ry(pitch)·Rx(roll)
    world = np.einsum("nij,nj->ni", R, plain) + rpy[:, 3:]
    want = (world - frame[:3, 3]) @ frame[:3, :3]
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.skipif(not REFERENCE_CALIB.is_file(), reason="reference Waymo calibration not available")
def test_round_trip_with_the_reference_top_calibration():
    cal = json.loads(REFERENCE_CALIB.read_text())["lasers"]["TOP"]
    E = np.array(cal["extrinsic_4x4_rowmajor"]).reshape(4, 4)
    incl = beam_inclinations(np.array(cal["beam_inclinations_rad"]), cal["beam_inclination_min_rad"],
                             cal["beam_inclination_max_rad"], 64)
    rng = np.random.default_rng(2)
    pts = rng.uniform([-40, -40, -1], [40, 40, 2], (5000, 3))
    img, first, pix = build_range_image(pts, E, incl, 2650)
    kept = pts[first]
    got = range_image_to_points(img, E, incl)
    order = np.lexsort((pix[:, 1], pix[:, 0]))
    np.testing.assert_allclose(np.linalg.norm(to_sensor(got, E), axis=1),
                               np.linalg.norm(to_sensor(kept[order], E), axis=1), rtol=1e-6)


# ---------------------------------------------------------------- a segment on disk

def _list(rows, t):
    """list<t> column; None rows are nulls."""
    lengths = [0 if r is None else len(r) for r in rows]
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
    values = pa.array(np.concatenate([np.asarray(r) for r in rows if r is not None]), type=t)
    mask = pa.array([r is None for r in rows])
    return pa.ListArray.from_arrays(offsets, values, type=pa.list_(t), mask=mask)


def _fixed(rows, t, n):
    return pa.array([list(r) for r in rows], type=pa.list_(t, n))


def write(root: Path, tag: str, cols: dict[str, pa.Array]) -> Path:
    path = root / "training" / tag / f"{SEG}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(cols), path)
    return path


def person_points(center, size, heading, n, rng) -> np.ndarray:
    """Points well inside a box (≤ 60 % of each half size)."""
    local = rng.uniform(-0.6, 0.6, (n, 3)) * np.asarray(size) / 2
    c, s = math.cos(heading), math.sin(heading)
    return np.asarray(center) + local @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T


PED = dict(center=np.array([11.0, 2.0, 0.9]), size=np.array([0.9, 0.8, 1.8]), heading=0.4)
GHOST = dict(center=np.array([-25.0, 30.0, 0.9]), size=np.array([0.8, 0.8, 1.7]), heading=0.0)
CAR = dict(center=np.array([8.0, -6.0, 0.8]), size=np.array([4.5, 2.0, 1.6]), heading=0.1)
PED_FRAMES = (0, 1, 3)       # the pedestrian is not labelled in frame 2


def segment(tmp_path: Path, deviant: bool = False, moved: np.ndarray | None = None,
            skip: tuple[str, ...] = ()) -> tuple[Path, dict]:
    """Four TOP + FRONT frames; a walking pedestrian, an empty pedestrian box, a car.

    `moved`: 4×4 transform from the frame's vehicle pose to the vehicle at scan time
    (then lidar_pose/vehicle_pose are written so the reader can undo it).
    `deviant`: the test-data deviations of formats.md §3 (string laser names, float32).
    """
    rng = np.random.default_rng(7)
    f64 = pa.float32() if deviant else pa.float64()
    laser_col = (pa.array(["TOP", "FRONT"], pa.string()) if deviant else pa.array([1, 2], pa.int8()))
    front_incl = beam_inclinations(None, *FRONT_RANGE, FRONT_HW[0])
    write(tmp_path, "lidar_calibration", {
        "key.segment_context_name": pa.array([SEG, SEG]),
        "key.laser_name": laser_col,
        "[LiDARCalibrationComponent].extrinsic.transform": _fixed([TOP_E.ravel(), FRONT_E.ravel()], f64, 16),
        "[LiDARCalibrationComponent].beam_inclination.min": pa.array([TOP_INCL[0], FRONT_RANGE[0]], f64),
        "[LiDARCalibrationComponent].beam_inclination.max": pa.array([TOP_INCL[-1], FRONT_RANGE[1]], f64),
        "[LiDARCalibrationComponent].beam_inclination.values": _list([TOP_INCL, None], f64),
    })
    truth = {}
    lidar = {k: [] for k in ("ts", "laser", "v1", "s1", "v2", "s2")}
    background = rng.uniform([-50, -50, -0.5], [50, 50, 3], (6000, 3))
    background = background[np.linalg.norm(background[:, :2] - PED["center"][:2], axis=1) > 3]
    for k in range(4):
        ts = T0 + 100_000 * k
        center = PED["center"] + [0.15 * k, 0.0, 0.0]
        ped = person_points(center, PED["size"], PED["heading"], 400, rng)
        scene = np.concatenate([ped, background])
        scan = scene if moved is None else scene @ moved[:3, :3].T + moved[:3, 3]
        count = 0
        for laser, E, incl, W in ((1, TOP_E, TOP_INCL, TOP_HW[1]), (2, FRONT_E, front_incl, FRONT_HW[1])):
            img1, idx1, _ = build_range_image(scan, E, incl, W)
            # Points that lost their pixel in return 1 make up return 2.
            rest = np.setdiff1d(np.arange(len(scan)), idx1)
            img2, idx2, _ = build_range_image(scan[rest], E, incl, W)
            count += int((idx1 < len(ped)).sum() + (rest[idx2] < len(ped)).sum())
            lidar["ts"].append(ts)
            lidar["laser"].append(laser)
            lidar["v1"].append(img1.ravel())
            lidar["s1"].append(img1.shape)
            lidar["v2"].append(img2.ravel())
            lidar["s2"].append(img2.shape)
        truth[k] = dict(center=center, points=ped, count=count)
    if "lidar" not in skip:
        laser_names = {1: "TOP", 2: "FRONT"}
        write(tmp_path, "lidar", {
            "key.segment_context_name": pa.array([SEG] * len(lidar["ts"])),
            "key.frame_timestamp_micros": pa.array(lidar["ts"], pa.int64()),
            "key.laser_name": (pa.array([laser_names[l] for l in lidar["laser"]]) if deviant
                               else pa.array(lidar["laser"], pa.int8())),
            "[LiDARComponent].range_image_return1.values": _list(lidar["v1"], pa.float32()),
            "[LiDARComponent].range_image_return1.shape": _fixed(lidar["s1"], pa.int32(), 3),
            "[LiDARComponent].range_image_return2.values": _list(lidar["v2"], pa.float32()),
            "[LiDARComponent].range_image_return2.shape": _fixed(lidar["s2"], pa.int32(), 3),
        })
    rows = []
    for k in range(4):
        ts = T0 + 100_000 * k
        if k in PED_FRAMES:
            rows.append((ts, "ped-a", truth[k]["center"], PED["size"], PED["heading"], 2, 1))
        rows.append((ts, "ghost", GHOST["center"] + [0, 0, 5.0], GHOST["size"], 0.0, 2, 1))  # floats above ground
        rows.append((ts, "car-1", CAR["center"], CAR["size"], CAR["heading"], 1, 1))
    box_cols = {
        "key.segment_context_name": pa.array([SEG] * len(rows)),
        "key.frame_timestamp_micros": pa.array([r[0] for r in rows], pa.int64()),
        "key.laser_object_id": pa.array([r[1] for r in rows]),
        **{f"[LiDARBoxComponent].box.center.{a}": pa.array([r[2][i] for r in rows], f64)
           for i, a in enumerate("xyz")},
        **{f"[LiDARBoxComponent].box.size.{a}": pa.array([r[3][i] for r in rows], f64)
           for i, a in enumerate("xyz")},
        "[LiDARBoxComponent].box.heading": pa.array([r[4] for r in rows], f64),
        "[LiDARBoxComponent].type": pa.array([r[5] for r in rows], pa.int8()),
        "[LiDARBoxComponent].num_lidar_points_in_box": pa.array([0] * len(rows), pa.int64()),
        "[LiDARBoxComponent].difficulty_level.detection": pa.array([r[6] for r in rows], pa.int8()),
    }
    if "heading" in skip:
        del box_cols["[LiDARBoxComponent].box.heading"]
    write(tmp_path, "lidar_box", box_cols)
    # Keypoints in frames 0 and 3: shoulders, a hip, head centre, and an unmapped nose.
    kp_types = [5, 13, 8, 20, 1]
    kp = {k: truth[k]["center"] + rng.normal(0, 0.3, (len(kp_types), 3)) for k in (0, 3)}
    int_t = pa.int32() if deviant else pa.int8()
    write(tmp_path, "lidar_hkp", {
        "key.segment_context_name": pa.array([SEG, SEG]),
        "key.frame_timestamp_micros": pa.array([T0, T0 + 300_000], pa.int64()),
        "key.laser_object_id": pa.array(["ped-a", "ped-a"]),
        "[LiDARHumanKeypointsComponent].lidar_keypoints[*].type": _list([kp_types, kp_types], int_t),
        **{f"[LiDARHumanKeypointsComponent].lidar_keypoints[*].keypoint_3d.location_m.{a}":
           _list([kp[0][:, i], kp[3][:, i]], f64) for i, a in enumerate("xyz")},
        "[LiDARHumanKeypointsComponent].lidar_keypoints[*].keypoint_3d.visibility.is_occluded":
            _list([[False] * 5, [True] + [False] * 4], pa.bool_()),
    })
    if moved is not None:
        frame = np.eye(4)
        frame[:3, :3] = Rotation.from_euler("z", 0.3).as_matrix()
        frame[:3, 3] = [100.0, 50.0, 3.0]
        pixel = frame @ np.linalg.inv(moved)       # world ← vehicle at scan time
        rpy = Rotation.from_matrix(pixel[:3, :3]).as_euler("ZYX")[::-1]
        pose_img = np.broadcast_to(np.concatenate([rpy, pixel[:3, 3]]), TOP_HW + (6,)).astype(np.float32)
        write(tmp_path, "lidar_pose", {
            "key.segment_context_name": pa.array([SEG] * 4),
            "key.frame_timestamp_micros": pa.array([T0 + 100_000 * k for k in range(4)], pa.int64()),
            "key.laser_name": pa.array([1] * 4, pa.int8()),
            "[LiDARPoseComponent].range_image_return1.values": _list([pose_img.ravel()] * 4, pa.float32()),
            "[LiDARPoseComponent].range_image_return1.shape": _fixed([pose_img.shape] * 4, pa.int32(), 3),
        })
        write(tmp_path, "vehicle_pose", {
            "key.segment_context_name": pa.array([SEG] * 4),
            "key.frame_timestamp_micros": pa.array([T0 + 100_000 * k for k in range(4)], pa.int64()),
            "[VehiclePoseComponent].world_from_vehicle.transform": _fixed([frame.ravel()] * 4, f64, 16),
        })
    return tmp_path, {"truth": truth, "kp": kp, "kp_types": kp_types}


def check_crops(seqs, info, frame: str, atol: float) -> None:
    truth = info["truth"]
    ids = [[int(f.split("/")[1]) for f in s.frame_ids] for s in seqs]
    assert ids == [[T0, T0 + 100_000], [T0 + 300_000]]
    for s in seqs:
        for t, fid in enumerate(s.frame_ids):
            k = (int(fid.split("/")[1]) - T0) // 100_000
            c = truth[k]["center"]
            shift = c if frame == "box" else TOP_E[:3, 3]
            assert len(s.points[t]) == truth[k]["count"]
            # Every crop point lies within a pixel's quantisation of a true pedestrian point.
            d, _ = cKDTree(truth[k]["points"] - shift).query(s.points[t])
            assert d.max() < atol
            np.testing.assert_allclose(s.distance[t], math.hypot(*(c - TOP_E[:3, 3])[:2]), atol=1e-5)
            np.testing.assert_allclose(s.center[t], c - TOP_E[:3, 3], atol=1e-5)
        assert s.sensor_height == pytest.approx(2.184)


@pytest.mark.parametrize("deviant", [False, True])
def test_segment_crops_sequences_and_keypoints(tmp_path, deviant):
    root, info = segment(tmp_path, deviant=deviant)
    reader = WaymoV2(root, crop=CropOptions(frame="box", margin=0.0, ground_eps=None))
    seqs = list(reader.sequences())
    check_crops(seqs, info, "box", atol=0.06)
    assert reader.summary.skipped == {"no points in box": 4}          # the ghost box, 4 frames
    assert any("no lidar_pose" in n for n in reader.summary.notes)
    # Keypoints at SMPL slots, box-centred; frame 1 has none; NOSE is not mapped.
    first, last = seqs
    slots = [WAYMO_TO_SMPL[t] for t in info["kp_types"][:4]]
    assert slots == [16, 17, 1, 15]
    np.testing.assert_array_equal(np.flatnonzero(first.keypoints_mask[0]), sorted(slots))
    assert not first.keypoints_mask[1].any()
    tol = 1e-5 if deviant else 1e-12
    for seq, t, k in ((first, 0, 0), (last, 0, 3)):
        c = info["truth"][k]["center"]
        np.testing.assert_allclose(seq.keypoints[t, slots], info["kp"][k][:4] - c, atol=tol)
        assert not seq.keypoints[t, ~seq.keypoints_mask[t]].any()


def test_sensor_frame_single_laser_and_return_selection(tmp_path):
    root, info = segment(tmp_path)
    seqs = list(WaymoV2(root, crop=CropOptions(frame="sensor", margin=0.0, ground_eps=None)).sequences())
    check_crops(seqs, info, "sensor", atol=0.06)
    top_only = list(WaymoV2(root, crop=CropOptions(margin=0.0, ground_eps=None), lasers=("TOP",)).sequences())
    both = [len(p) for s in seqs for p in s.points]
    top = [len(p) for s in top_only for p in s.points]
    assert all(0 < a < b for a, b in zip(top, both))


def test_top_pose_compensation(tmp_path):
    moved = np.eye(4)
    moved[:3, :3] = Rotation.from_euler("z", 0.02).as_matrix()
    moved[:3, 3] = [-0.6, 0.1, 0.0]      # the car was 0.6 m behind when this scan was taken
    root, info = segment(tmp_path, moved=moved)
    opts = CropOptions(frame="box", margin=0.0, ground_eps=None)
    seqs = list(WaymoV2(root, crop=opts, lasers=("TOP",)).sequences())
    truth = info["truth"]
    for s in seqs:
        for t, fid in enumerate(s.frame_ids):
            k = (int(fid.split("/")[1]) - T0) // 100_000
            d, _ = cKDTree(truth[k]["points"] - truth[k]["center"]).query(s.points[t])
            assert d.max() < 0.06
    raw = list(WaymoV2(root, crop=opts, lasers=("TOP",), pose_compensation=False).sequences())
    # Uncompensated, the pedestrian sits 0.6 m off; almost nothing falls in its box.
    assert sum(len(p) for s in raw for p in s.points) < 0.2 * sum(len(p) for s in seqs for p in s.points)


def test_missing_columns_and_files_are_named(tmp_path):
    root, _ = segment(tmp_path, skip=("heading",))
    with pytest.raises(InputError, match=r"lidar_box/1234_000_000\.parquet: missing column\(s\) "
                                         r"\['\[LiDARBoxComponent\]\.box\.heading'\]"):
        list(WaymoV2(root).sequences())
    (root / "training" / "lidar_box" / f"{SEG}.parquet").unlink()
    with pytest.raises(InputError, match=r"lidar_box/1234_000_000\.parquet: component file not found"):
        list(WaymoV2(root).sequences())
    with pytest.raises(InputError, match="lasers"):
        WaymoV2(root, lasers=("MIDDLE",))
    with pytest.raises(InputError, match="expected a lidar/ component folder"):
        WaymoV2(tmp_path / "empty").units()
