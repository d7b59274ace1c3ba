"""`lidarcap data sensor-check`: real crop counts per distance against the simulated sensor."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lidarcap.cli import main
from lidarcap.sensor_check import binned_medians, real_counts, simulate_counts
from common.layout import NUM_POINTS, fix_points_num, write_split

KITTI_REF = Path(__file__).resolve().parents[3] / "shared" / "reference" / "kitti" / "object"


def crop_file(path: Path, counts: list[int], distances: list[float], height: float | None = 1.73) -> Path:
    """A prepared-layout file: one single-frame sequence per crop, padded to 16 frames."""
    rs = np.random.default_rng(0)
    n = 16 * len(counts)
    raw, clouds = [], []
    frames = {"pose": np.zeros((n, 72)), "shape": np.zeros((n, 10)), "trans": np.zeros((n, 3)),
              "full_joints": np.zeros((n, 24, 3)), "points_num": np.zeros(n), "distance": np.zeros(n),
              "is_pad": np.ones(n, bool), "seq_id": np.repeat(np.arange(len(counts)), 16),
              "frame_id": np.tile(np.arange(16), len(counts)), "has_labels": np.zeros(n, bool)}
    if height is not None:
        frames["sensor_height"] = np.full(n, height)
    for k, (c, d) in enumerate(zip(counts, distances)):
        pts = rs.normal(0, 0.3, (c, 3))
        for f in range(16):
            raw.append(pts)
            clouds.append(fix_points_num(pts, rs))
        frames["points_num"][16 * k:16 * k + 16] = min(c, NUM_POINTS)
        frames["distance"][16 * k:16 * k + 16] = d
        frames["is_pad"][16 * k] = False
    frames["point_clouds"] = np.stack(clouds)
    return write_split(path, frames, ragged={"raw_points": raw})


def test_real_counts_and_bins_by_hand(tmp_path):
    path = crop_file(tmp_path / "c.hdf5", [600, 300, 120, 80, 40], [8.5, 9.5, 15.2, 16.9, 23.0])
    r = real_counts(path)
    np.testing.assert_array_equal(r["count"], [600, 300, 120, 80, 40])     # raw counts, not capped at 512
    np.testing.assert_allclose(r["distance"], [8.5, 9.5, 15.2, 16.9, 23.0])
    assert r["height"] == pytest.approx(1.73) and not r["capped"]
    rows = binned_medians(r["distance"], r["count"], np.array([8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 24.0]))
    assert [x["n"] for x in rows] == [2, 0, 0, 1, 1, 1]
    assert [x["median"] for x in rows] == [450.0, None, None, 120.0, 80.0, 40.0]


def test_simulated_counts_follow_the_beam_geometry():
    """Points on an unoccluded person ≈ (beams between feet and head) × (body width / column
    spacing). With the walker's stature measured on the free body's walking vertices and an
    effective silhouette width of 0.35 m (an assumption of this estimate, so the tolerance
    is wide), the simulator must agree within ±40 %, and deterministically for a seed."""
    from motions.body import load_body_model
    from motions.library import make_clip
    from simulate import load_sensor

    body = load_body_model("free")
    walk = make_clip("walking", seconds=2.0, fps=10.0, seed=2, body=body)
    # Clip frames are Y up: stature = vertical extent of the posed vertices.
    stature = float(np.median(np.ptp(body.forward(walk.pose).vertices[..., 1], axis=1)))
    assert 1.5 < stature < 1.9
    d = np.array([10.0, 20.0])
    sim = simulate_counts("velodyne-hdl-64e", d, 1.73, draws=6, seed=2, progress=False)
    el = np.tan(np.deg2rad(np.asarray(load_sensor("velodyne-hdl-64e").beams.elevation_deg)))
    beams = [((el * x > -1.73) & (el * x < -1.73 + stature)).sum() for x in d]
    estimate = np.array([b * 0.35 / (x * 2 * math.pi / 2083) for b, x in zip(beams, d)])
    ratio = np.median(sim, axis=1) / estimate
    assert np.all((ratio > 0.6) & (ratio < 1.4)), (np.median(sim, axis=1), estimate)
    np.testing.assert_array_equal(sim, simulate_counts("velodyne-hdl-64e", d, 1.73, draws=6, seed=2,
                                                       progress=False))


def test_sensor_check_cli_outputs(tmp_path, capsys):
    path = crop_file(tmp_path / "c.hdf5", [300, 60], [10.0, 20.0], height=None)
    out = tmp_path / "out"
    assert main(["data", "sensor-check", "--real", str(path), "--sensor", "waymo-top", "--out", str(out),
                 "--draws", "3", "--quiet"]) == 0
    assert "sim median" in capsys.readouterr().out
    m = json.loads((out / "sensor_check.json").read_text())
    # The file holds no height: the Waymo TOP mount, z = 2.184 m in the vehicle_from_lidar
    # extrinsic of reference/sensors.md 3.
    assert m["height_from"] == "preset" and m["sensor_height_m"] == pytest.approx(2.184, abs=0.005)
    assert [c["real"] for c in m["per_crop"]] == [300, 60]
    sims = [c["sim_median"] for c in m["per_crop"]]
    assert sims[0] > 2 * sims[1] > 0      # a closer person gets many more points
    assert [(b["real_n"], b["sim_n"]) for b in m["bins"] if b["real_n"]] == [(1, 3), (1, 3)]
    img = np.asarray(Image.open(out / "points_vs_distance.png").convert("L"))
    assert img.shape[1] > 500 and img.std() > 10


def test_sensor_check_bad_input(tmp_path, capsys):
    assert main(["data", "sensor-check", "--real", str(tmp_path / "none.hdf5"), "--sensor", "waymo-top",
                 "--out", str(tmp_path / "o")]) == 2
    assert "not found" in capsys.readouterr().err
    path = crop_file(tmp_path / "c.hdf5", [300], [10.0])
    assert main(["data", "sensor-check", "--real", str(path), "--sensor", "waymo-top", "--out",
                 str(tmp_path / "o"), "--draws", "0"]) == 2
    assert "--draws" in capsys.readouterr().err


@pytest.mark.skipif(not (KITTI_REF / "training" / "velodyne").is_dir(), reason="KITTI reference files absent")
def test_kitti_reference_counts_against_simulation(tmp_path):
    """The reference pedestrians (377 points at 8.93 m, 70 at 24.82 m) against the simulated
    HDL-64E at 1.73 m: the simulation must land within a factor 2 of each."""
    assert main(["data", "prepare", "kitti", "--root", str(KITTI_REF), "--out", str(tmp_path),
                 "--margin", "0", "--ground-eps", "none", "--quiet"]) == 0
    out = tmp_path / "check"
    assert main(["data", "sensor-check", "--real", str(tmp_path / "kitti_training.hdf5"),
                 "--sensor", "velodyne-hdl-64e", "--out", str(out), "--draws", "16", "--quiet"]) == 0
    m = json.loads((out / "sensor_check.json").read_text())
    crops = sorted(m["per_crop"], key=lambda c: c["distance"])
    assert [round(c["distance"], 2) for c in crops] == [8.93, 24.82]
    assert [c["real"] for c in crops] == [377, 70]
    for c in crops:
        assert 0.5 < c["sim_median"] / c["real"] < 2.0, crops
