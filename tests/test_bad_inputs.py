"""Malformed and absurd input files: each is refused with one line naming the file and
the field, never a traceback or a silently wrong result (issue 17).

Every case writes the bad file in the real format (tmp_path) and runs the reader the
user runs: the CLI verb where there is one (exit 2, one line on stderr), else the loader.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import yaml

from lidarcap.cli import main
from common.errors import InputError
from motions.amass import read_amass
from motions.bvh import read_bvh
from simulate.ouster_metadata import OUSTER_MODES
from simulate.sensors import load_sensor
from tests.fixtures.smpl_files import stick_model, write_official_pkl
from tests.motions.test_amass import T as AMASS_FRAMES
from tests.motions.test_amass import write_smplh
from tests.motions.test_bvh import TINY
from tests.realdata.test_kitti import CENTER, SIZE, YAW, label_fields, object_tree, scene
from tests.simulate.test_sensors import _legacy_meta
from realdata.boxes import check_box
from realdata.lidarhuman26m import _read_ids, read_ply_points

REPO = Path(__file__).resolve().parents[1]


def refused(capsys, argv: list[str], *expected: str) -> str:
    """Run the CLI; it must exit 2 with one stderr line holding every `expected` text."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lidarcap: error: ") and "\n" not in err, err
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"
    return err


# ------------------------------------------------------------------ SMPL body files

def _npz(tmp_path: Path, name: str, **changes) -> Path:
    arrays = stick_model()
    arrays.update(changes)
    path = tmp_path / f"{name}.npz"
    np.savez(path, **arrays)
    return path


def _kintree(mutate) -> np.ndarray:
    kt = stick_model()["kintree_table"].astype(np.float64)
    mutate(kt)
    return kt


def _negative_weight() -> np.ndarray:
    w = stick_model()["weights"].copy()
    w[4, 0], w[4, 1] = -0.5, w[4, 1] + 0.5          # the row still sums to 1
    return w


V = len(stick_model()["v_template"])


@pytest.mark.parametrize("name, changes, field, expected", [
    ("kintree_string", {"kintree_table": np.array([["a"] * 24, ["b"] * 24])},
     "kintree_table", "expected integer joint ids, got dtype <U1"),
    ("kintree_nan", {"kintree_table": _kintree(lambda k: k.__setitem__((0, 5), np.nan))},
     "kintree_table", "NaN, inf or fractions"),
    ("kintree_fraction", {"kintree_table": _kintree(lambda k: k.__setitem__((0, 5), 2.5))},
     "kintree_table", "NaN, inf or fractions"),
    ("kintree_duplicate_ids", {"kintree_table": _kintree(lambda k: k.__setitem__((1, 1), 0))},
     "kintree_table", "must be unique"),
    ("zero_vertices", {"v_template": np.zeros((0, 3))}, "v_template", "at least one vertex, got 0"),
    ("zero_faces", {"f": np.zeros((0, 3), np.uint32)}, "f", "at least one face, got 0"),
    # All-zero skinning collapses every posed vertex onto the origin: height 0.000 m.
    ("zero_weights", {"weights": np.zeros((V, 24))}, "weights",
     f"the weights of {V} vertex(s) do not sum to 1 (first: vertex 0, sum 0)"),
    ("weights_sum_3", {"weights": stick_model()["weights"] * np.where(np.arange(V) == 7, 3.0, 1.0)[:, None]},
     "weights", "the weights of 1 vertex(s) do not sum to 1 (first: vertex 7, sum 3)"),
    ("negative_weight", {"weights": _negative_weight()}, "weights", "vertex 4 has a negative weight -0.5"),
    ("zero_regressor", {"J_regressor": np.zeros((24, V))}, "J_regressor",
     "the weights of 24 joint(s) do not sum to 1"),
])
def test_bad_smpl_npz_is_refused_by_body_info(tmp_path, capsys, name, changes, field, expected):
    path = _npz(tmp_path, name, **changes)
    refused(capsys, ["body", "info", "--body", str(path)], str(path), f"field '{field}'", expected)


def _tampered_pkl(tmp_path: Path, name: str, mutate) -> Path:
    arrays = stick_model()
    m = scipy.sparse.csc_matrix(arrays["J_regressor"])
    mutate(m)
    path = tmp_path / f"{name}.pkl"
    write_official_pkl(path, arrays, j_regressor=m)
    return path


def _set(attr: str, index: int, value):
    def mutate(m):
        arr = getattr(m, attr).copy()
        arr[index] = value
        setattr(m, attr, arr)
    return mutate


@pytest.mark.parametrize("name, mutate, expected", [
    # 24 x 4e10 float64 is 7 TiB: refused from the stated shape, before any allocation.
    ("7tib_shape", lambda m: setattr(m, "_shape", (24, 40_000_000_000)),
     f"sparse matrix of shape (24, 40000000000); expected (24, {V})"),
    ("index_too_big", _set("indices", 3, 1_000_000),
     "index out of range: indices lie in [0, 1000000], expected [0, 24)"),
    ("index_negative", _set("indices", 3, -5), "index out of range: indices lie in [-5, 23]"),
    ("indptr_past_end", _set("indptr", -1, 1_000_000), "inconsistent indptr/indices/data (1000000 entries"),
    ("indptr_decreasing", lambda m: setattr(m, "indptr", np.r_[0, m.indptr[-2:0:-1], m.indptr[-1]]),
     "inconsistent indptr/indices/data"),
    ("shape_strings", lambda m: setattr(m, "_shape", ("a", "b")), "shape ('a', 'b'); expected two integers"),
])
def test_tampered_sparse_regressor_is_refused(tmp_path, capsys, name, mutate, expected):
    path = _tampered_pkl(tmp_path, name, mutate)
    refused(capsys, ["body", "info", "--body", str(path)], str(path), "field 'J_regressor'", expected)


def test_untampered_pickle_still_loads_and_reports_its_height(tmp_path, capsys):
    path = _tampered_pkl(tmp_path, "fine", lambda m: None)
    assert main(["body", "info", "--body", str(path)]) == 0
    rest = stick_model()["v_template"]
    # One-hot-dominant weights and a zero pose: the T-pose mesh is the template itself.
    assert f"height (T-pose, beta=0): {np.ptp(rest[:, 1]):.3f} m" in capsys.readouterr().out


def test_empty_npz_body_file(tmp_path, capsys):
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    refused(capsys, ["body", "info", "--body", str(path)], str(path), "not a valid .npz archive")


# ------------------------------------------------------------------ AMASS

@pytest.mark.parametrize("changes, expected", [
    ({"poses": np.full((AMASS_FRAMES, 156), "a")}, "key 'poses': expected numbers, got dtype <U1"),
    ({"poses": np.zeros((AMASS_FRAMES, 156), complex)}, "key 'poses': expected numbers, got dtype complex128"),
    ({"poses": np.full((AMASS_FRAMES, 156), 1e300)}, "pose value 1e+300 at frame 0, column 0 exceeds 100"),
    ({"trans": np.full((AMASS_FRAMES, 3), "x")}, "key 'trans': expected numbers"),
    ({"trans": np.full((AMASS_FRAMES, 3), 1e300)}, "key 'trans' reaches 1e+300"),
    ({"mocap_framerate": np.array("fast")}, "key 'mocap_framerate': expected numbers, got dtype <U4"),
    ({"mocap_framerate": np.array("120")}, "key 'mocap_framerate': expected numbers"),
    ({"mocap_framerate": np.array(True)}, "key 'mocap_framerate': expected numbers, got dtype bool"),
    ({"mocap_framerate": np.array([120.0, 60.0])}, "expected a single frame rate, got an array of shape (2,)"),
    ({"mocap_framerate": np.array(1e300)}, "1e+300 Hz is out of range; expected a frame rate in [0.1, 10000] Hz"),
    ({"mocap_framerate": np.array(1e-300)}, "1e-300 Hz is out of range"),
    ({"betas": np.array(["a", "b"])}, "key 'betas': expected numbers"),
    ({"betas": np.zeros((AMASS_FRAMES, 16))}, "key 'betas': expected one shape vector (B,)"),
    ({"gender": np.array(["male", "female"])}, "key 'gender': expected a string"),
])
def test_bad_amass_is_refused_by_convert(tmp_path, capsys, changes, expected):
    path = write_smplh(tmp_path / "bad.npz", **changes)
    out = tmp_path / "clip.npz"
    refused(capsys, ["motions", "convert", str(path), "--out", str(out)], str(path), expected)
    assert not out.exists()


def test_amass_rate_as_one_element_array_and_bytes_gender_are_read(tmp_path):
    path = write_smplh(tmp_path / "ok.npz", mocap_framerate=np.array([60.0]), gender=np.array(b"female"))
    d = read_amass(path)
    assert d["fps"] == 60.0 and d["gender"] == "female"


def test_empty_amass_file(tmp_path):
    path = tmp_path / "empty.npz"
    path.write_bytes(b"")
    with pytest.raises(InputError, match="empty.npz: cannot read as an AMASS .npz"):
        read_amass(path)


# ------------------------------------------------------------------ BVH

DEEP = ("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n"
        + "".join(f"JOINT j{i}\n{{\nOFFSET 0 1 0\n" for i in range(500)) + "}\n" * 501
        + "MOTION\nFrames: 1\nFrame Time: 0.01\n0 0 0\n")


@pytest.mark.parametrize("text, expected", [
    # Line 10 declares a second joint 'A'; the first is on line 6.
    (TINY.replace("JOINT B", "JOINT A"), "bad.bvh:10: joint name 'A' is used twice (first at line 6)"),
    (TINY.replace("JOINT A", "JOINT Hips"), "bad.bvh:6: joint name 'Hips' is used twice (first at line 2)"),
    (TINY.replace("OFFSET 0 2 0", "OFFSET nan 2 0"), "bad.bvh:8: OFFSET of A: expected a finite number, got 'nan'"),
    (TINY.replace(".0083333", "1e-300"), "bad.bvh:23: Frame Time 1e-300 s is out of range"),
    (TINY.replace(".0083333", "1e300"), "bad.bvh:23: Frame Time 1e+300 s is out of range"),
    (TINY.replace("0 0 0 90 0 0 0 90 0 0 90 0", "0 0 0 1e300 0 0 0 90 0 0 90 0"),
     "bad.bvh:25: motion line 1 has a rotation beyond 10000 degrees"),
    (TINY.replace("0 0 0 90 0 0 0 90 0 0 90 0", "0 0 0 inf 0 0 0 90 0 0 90 0"),
     "bad.bvh:25: motion line 1 holds NaN or inf"),
    (DEEP, "joints nested more than 200 deep"),
])
def test_bad_bvh_is_refused_with_its_line(tmp_path, text, expected):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        read_bvh(path)
    assert expected in str(err.value)


def test_duplicate_bvh_joint_names_are_refused_by_convert(tmp_path, capsys):
    path = tmp_path / "dup.bvh"
    path.write_text(TINY.replace("JOINT B", "JOINT A"))
    refused(capsys, ["motions", "convert", str(path), "--out", str(tmp_path / "c.npz")],
            "dup.bvh:10: joint name 'A' is used twice")


# ------------------------------------------------------------------ KITTI

def _kitti(tmp_path: Path, labels: list[str] | None = None, calib: dict[str, np.ndarray] | None = None) -> Path:
    root = object_tree(tmp_path, scene(np.random.default_rng(1)))
    base = root / "training"
    if labels is not None:
        (base / "label_2" / "000007.txt").write_text("\n".join(labels) + "\n")
    if calib:
        path = base / "calib" / "000007.txt"
        lines = [f"{line.split()[0]} " + " ".join(f"{v:.12e}" for v in np.ravel(calib[line.split()[0]]))
                 if line.split()[0] in calib else line for line in path.read_text().splitlines()]
        path.write_text("\n".join(lines) + "\n")
    return root


def _label(field: int, value: str) -> list[str]:
    f = label_fields(CENTER, SIZE, YAW).split()
    f[field] = value
    return [" ".join(f)]


def _prepare(root: Path, out: Path, source: str = "kitti", *extra: str) -> list[str]:
    return ["data", "prepare", source, "--root", str(root), "--out", str(out), "--quiet", *extra]


_TR = np.array([[0, -1, 0, 0.05], [0, 0, -1, -0.08], [1, 0, 0, -0.27]], float)


@pytest.mark.parametrize("calib, expected", [
    ({"R0_rect:": np.zeros((3, 3))}, "calib/000007.txt:5: key R0_rect: the 3x3 rotation part is singular"),
    ({"Tr_velo_to_cam:": _TR * [[1, 0, 1, 1]]},                     # column 1 zeroed
     "000007.txt:6: key Tr_velo_to_cam: the 3x3 rotation part is singular"),
    ({"R0_rect:": 1000 * np.eye(3)}, "key R0_rect: the 3x3 rotation part is not a rotation (determinant 1e+09)"),
    ({"R0_rect:": np.diag([1.0, 1.0, -1.0])}, "key R0_rect: the 3x3 rotation part is not a rotation (determinant -1)"),
    ({"R0_rect:": np.full((3, 3), np.nan)}, "000007.txt:5: key R0_rect: contains NaN or inf"),
])
def test_bad_kitti_calibration_is_refused(tmp_path, capsys, calib, expected):
    root = _kitti(tmp_path, calib=calib)
    refused(capsys, _prepare(root, tmp_path / "out"), expected)


@pytest.mark.parametrize("field, value, expected", [
    (2, "nan", "000007.txt:1: field 'occluded' is NaN or inf"),
    (2, "1.5", "000007.txt:1: field 'occluded' is 1.5; expected 0, 1, 2, 3 (or -1)"),
    (2, "-7", "field 'occluded' is -7"),
    (1, "nan", "000007.txt:1: field 'truncated' is NaN or inf"),
    (1, "1.7", "field 'truncated' is 1.7; expected a value in [0, 1] (or -1)"),
    (11, "inf", "000007.txt:1: field 'location x' is NaN or inf"),
    (14, "nan", "field 'rotation_y' is NaN or inf"),
    # h, w, l are fields 8-10: a 1e300 m box would crop the whole scan as a pedestrian.
    (8, "1e300", "000007.txt:1: Pedestrian: box size [0.9, 0.6, 1e+300] m; expected each side in (0, 10] m"),
    (8, "-1.8", "box size [0.9, 0.6, -1.8] m"),
])
def test_bad_kitti_label_is_refused(tmp_path, capsys, field, value, expected):
    root = _kitti(tmp_path, labels=_label(field, value))
    refused(capsys, _prepare(root, tmp_path / "out"), expected)


def test_big_vehicle_box_does_not_stop_a_pedestrian_run(tmp_path, capsys):
    # A 12 m truck next to the pedestrian is neither cropped nor refused.
    truck = label_fields([30.0, 10.0, -0.2], [12.0, 2.5, 3.2], 0.0, kind="Truck")
    root = _kitti(tmp_path, labels=[label_fields(CENTER, SIZE, YAW), truck])
    assert main(_prepare(root, tmp_path / "out")) == 0


def test_kitti_scan_with_nan_points_is_refused(tmp_path, capsys):
    root = _kitti(tmp_path)
    scan = root / "training" / "velodyne" / "000007.bin"
    pts = np.fromfile(scan, "<f4").reshape(-1, 4)
    pts[3, 1] = np.nan
    pts.tofile(scan)
    refused(capsys, _prepare(root, tmp_path / "out"), "velodyne/000007.bin: 1 of",
            "records hold NaN or inf (first: record 3)")


def test_kitti_tracking_sequence_ids_must_be_numbers(tmp_path, capsys):
    refused(capsys, _prepare(tmp_path, tmp_path / "out", "kitti-tracking", "--sequences", "abc"),
            "sequences: ['abc']: expected tracking sequence numbers")


def test_box_bounds():
    check_box(np.zeros(3), np.array([10.0, 0.5, 1.8]), 0.3, "here")      # at the bound: kept
    for size, yaw in (([10.01, 0.5, 1.8], 0.0), ([0.0, 0.5, 1.8], 0.0), ([0.5, 0.5, 1.8], math.inf)):
        with pytest.raises(InputError, match="^here: box"):
            check_box(np.zeros(3), np.array(size), yaw, "here")


def test_huge_waymo_pedestrian_box_is_refused(tmp_path):
    import pyarrow.parquet as pq

    from tests.realdata.test_waymo import SEG, segment
    from realdata.waymo import WaymoV2

    root, _ = segment(tmp_path)
    path = root / "training" / "lidar_box" / f"{SEG}.parquet"
    table = pq.read_table(path)
    col = "[LiDARBoxComponent].box.size.z"
    ped = np.array(table.column("key.laser_object_id").to_pylist()) == "ped-a"
    sizes = np.where(ped, 1e300, table.column(col).to_numpy())
    pq.write_table(table.set_column(table.column_names.index(col), col, [sizes]), path)
    with pytest.raises(InputError, match=r"lidar_box/1234_000_000\.parquet: row 0 \(pedestrian ped-a\): "
                                         r"box size \[0\.9, 0\.8, 1e\+300\] m"):
        list(WaymoV2(root).sequences())


# ------------------------------------------------------------------ Velodyne calibration YAML

def _velodyne(tmp_path: Path, laser: dict | None = None, **top) -> Path:
    lasers = [{"laser_id": i, "rot_correction": 0.0, "vert_correction": 0.01 * i,
               "vert_offset_correction": 0.1, "horiz_offset_correction": 0.0} for i in range(16)]
    lasers[3].update(laser or {})
    path = tmp_path / "cal.yaml"
    path.write_text(yaml.safe_dump({"distance_resolution": 0.002, "lasers": lasers, **top}))
    return path


@pytest.mark.parametrize("laser, top, expected", [
    ({"vert_offset_correction": "abc"}, {}, "lasers[3].vert_offset_correction: expected a number of metres"),
    ({"vert_offset_correction": "0.1"}, {}, "got '0.1'"),
    ({"horiz_offset_correction": "x"}, {}, "lasers[3].horiz_offset_correction: expected a number"),
    ({"vert_offset_correction": math.nan}, {}, "lasers[3].vert_offset_correction"),
    ({"vert_offset_correction": True}, {}, "got True"),
    ({"vert_offset_correction": 1e300}, {}, "within +-1, got 1e+300"),
    ({"laser_id": 3.5}, {}, "lasers[3].laser_id: expected an integer, got 3.5"),
    ({}, {"num_lasers": "16"}, "num_lasers: expected an integer, got '16'"),
])
def test_bad_velodyne_numbers_are_refused(tmp_path, laser, top, expected):
    path = _velodyne(tmp_path, laser, **top)
    with pytest.raises(InputError) as err:
        load_sensor(path)
    assert str(err.value).startswith(f"{path}: ") and expected in str(err.value)


def test_null_velodyne_offset_reads_as_zero(tmp_path):
    # The driver's own files leave offsets out or null: both mean a beam origin on the axis.
    a = load_sensor(_velodyne(tmp_path, {"vert_offset_correction": None}))
    assert a.beams.origin_m[3] == (0.0, 0.0, 0.0)


# ------------------------------------------------------------------ Ouster modes

def _ouster_json(tmp_path: Path, mode: str) -> Path:
    meta = _legacy_meta()
    meta["lidar_mode"] = mode
    meta["data_format"] = {"pixels_per_column": 4}
    path = tmp_path / "meta.json"
    path.write_text(json.dumps(meta))
    return path


@pytest.mark.parametrize("mode", ["99999999x10", "2048x20", "1024x15", "0x10", "-1024x10"])
def test_ouster_metadata_mode_must_be_a_firmware_mode(tmp_path, mode):
    path = _ouster_json(tmp_path, mode)
    with pytest.raises(InputError, match=rf"meta\.json: lidar_mode '{mode}': not an Ouster lidar mode; "
                                         r"expected one of 512x10, 512x20, 1024x10, 1024x20, 2048x10, 4096x5"):
        load_sensor(path)


def test_every_ouster_firmware_mode_loads(tmp_path):
    # sensors.md 2.3: 512/1024/2048 x 10/20 Hz with columns * Hz <= 20480, plus 4096x5.
    expected = {(c, float(r)) for c in (512, 1024, 2048, 4096) for r in (5, 10, 20)
                if c * r <= 20480 and (r != 5 or c == 4096)}
    assert set(OUSTER_MODES) == expected
    for c, r in OUSTER_MODES:
        s = load_sensor(_ouster_json(tmp_path, f"{c}x{r:g}"))
        assert (s.columns, s.rate_hz) == (c, r)


@pytest.mark.parametrize("overrides, expected", [
    ({"columns": 3000}, "columns 3000 at rate_hz 10 (ouster-os1-128): not an Ouster lidar mode"),
    ({"rate_hz": 15.0}, "columns 1024 at rate_hz 15 (ouster-os1-128): not an Ouster lidar mode"),
    ({"columns": 2048, "rate_hz": 20.0}, "columns 2048 at rate_hz 20"),
    ({"columns": 99_999_999}, "99999999 columns x 128 beams is more than 10,000,000 rays per frame"),
])
def test_ouster_preset_overrides_must_keep_a_firmware_mode(overrides, expected):
    with pytest.raises(InputError, match="ouster-os1-128.yaml: ") as err:
        load_sensor("ouster-os1-128", overrides)
    assert expected in str(err.value)


def test_ouster_preset_override_to_another_mode_loads():
    assert load_sensor("ouster-os2-128", {"columns": 2048}).columns == 2048


def test_absurd_ray_counts_are_refused_for_every_kind():
    with pytest.raises(InputError, match="100000000 columns x 16 beams is more than 10,000,000 rays"):
        load_sensor("velodyne-vlp-16", {"columns": 100_000_000})
    with pytest.raises(InputError, match=r"pattern.rays_per_frame': 1000000000 is out of range"):
        load_sensor("livox-avia", {"pattern.rays_per_frame": 10 ** 9})


@pytest.mark.parametrize("edit, expected", [
    (lambda m: m["data_format"].update(column_window=[0.5, 511.7]), "column_window: expected two integer column"),
    (lambda m: m.update(prod_line=["x"]), "prod_line: expected a string, got ['x']"),
    (lambda m: m.update(lidar_origin_to_beam_origin_mm=math.nan), "lidar_origin_to_beam_origin_mm: expected a finite"),
    (lambda m: m["data_format"].update(columns_per_frame="512"), "columns_per_frame '512' disagrees"),
])
def test_bad_ouster_metadata_fields(tmp_path, edit, expected):
    meta = _legacy_meta()
    edit(meta)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(meta))
    with pytest.raises(InputError, match="m.json: ") as err:
        load_sensor(path)
    assert expected in str(err.value)


# ------------------------------------------------------------------ config files and --set

QUICK = str(REPO / "configs" / "simulate" / "quick.yaml")


def _simulate(config: str | Path, out: Path, *sets: str) -> list[str]:
    return ["simulate", "--config", str(config), "--out", str(out), *[a for s in sets for a in ("--set", s)]]


@pytest.mark.parametrize("sets, expected", [
    (("seed.x=1",), "--set seed.x: key 'seed' holds 0, not a mapping, so it has no key 'x'"),
    (("seed.x.y=1",), "key 'seed' holds 0, not a mapping"),
    (("scene.mount.heights.x=1",), "key 'scene.mount.heights' holds [4.9, 5.7, 6.5], not a mapping"),
    ((".x=1",), "--set .x: empty key part"),
    (("a..b=1",), "--set a..b: empty key part"),
    (("seed=[",), "--set 'seed=[': the value is not valid YAML (line 1, column 2: expected the node content"),
])
def test_bad_set_overrides(tmp_path, capsys, sets, expected):
    out = tmp_path / "out"
    refused(capsys, _simulate(QUICK, out, *sets), expected)
    assert not out.exists()


@pytest.mark.parametrize("text, sets, expected", [
    ("- 1\n- 2\n", (), "expected a mapping of config keys at the top level, got list"),
    ("- 1\n- 2\n", ("seed=1",), "expected a mapping of config keys at the top level, got list"),
    ("42\n", (), "got int"),
    (b"seed: 1\nname: caf\xe9\n", (), "not a UTF-8 text file"),
    ("seed: 1\nfps: 10\nseed: 2\n", (), "not valid YAML: line 3, column 1: found duplicate key 'seed' "
                                        "(first given on line 1)"),
    ("seed: [1,\n", (), "not valid YAML: line 2"),
])
def test_bad_config_files(tmp_path, capsys, text, sets, expected):
    path = tmp_path / "bad.yaml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    refused(capsys, _simulate(path, out, *sets), str(path), expected)
    assert not out.exists()


def test_yaml_merge_keys_may_still_override():
    from common.config import parse_yaml
    assert parse_yaml("base: &b {x: 1, y: 2}\nuse:\n  <<: *b\n  y: 3\n")["use"] == {"x": 1, "y": 3}


# ------------------------------------------------------------------ LiDARHuman26M release files

_PLY = b"ply\nformat ascii 1.0\nelement vertex %s\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize("data, expected", [
    (_PLY % b"abc" + b"1 2 3\n", "PLY element 'vertex': expected a count >= 0, got 'abc'"),
    (_PLY % b"-5" + b"1 2 3\n", "PLY element 'vertex': expected a count >= 0, got '-5'"),
    ((_PLY % b"0")[:-1], "PLY header ends without a newline after 'end_header'"),
])
def test_bad_ply_header(tmp_path, data, expected):
    path = tmp_path / "000001.ply"
    path.write_bytes(data)
    with pytest.raises(InputError) as err:
        read_ply_points(path)
    assert str(err.value) == f"{path}: {expected}"


def test_split_list_that_is_not_text(tmp_path):
    path = tmp_path / "train.txt"
    path.write_bytes(b"\xff\n")
    with pytest.raises(InputError, match="train.txt: not a UTF-8 list of sequence ids"):
        _read_ids(path)
