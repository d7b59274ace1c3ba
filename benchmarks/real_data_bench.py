"""Real-data conversion costs on synthetic inputs of the real sizes.

Waymo: range image → points for a TOP image (64 × 2650) and a short-range image
(200 × 600), with and without TOP pose compensation; ratio against the plain TOP
conversion, and the projected time for one 200-frame segment (5 lasers, 2 returns).
KITTI: the oriented in-box test on a 120,000-point HDL-64E-sized scan, ratio
against reading that scan from disk.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from realdata.boxes import in_box_mask
from realdata.kitti import read_velodyne
from realdata.waymo import range_image_to_points


def _seconds(fn, min_time: float) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_time:
        fn()
        n += 1
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds per measurement")
    args = ap.parse_args()
    rng = np.random.default_rng(0)

    E = np.eye(4)
    E[:3, 3] = [1.43, 0.0, 2.184]
    top = np.where(rng.random((64, 2650, 1)) < 0.9, rng.uniform(2, 75, (64, 2650, 1)), -1.0)
    top = np.concatenate([top, np.zeros((64, 2650, 3))], axis=-1).astype(np.float32)
    side = top[:, :600].repeat(4, axis=0)[:200]
    incl_top, incl_side = np.linspace(-0.31, 0.045, 64), np.linspace(-1.57, 0.52, 200)
    pose = np.concatenate([rng.normal(0, 0.01, (64, 2650, 3)), rng.normal(0, 1, (64, 2650, 3))], -1)
    frame = np.eye(4)

    t_top = _seconds(lambda: range_image_to_points(top, E, incl_top), args.min_time)
    t_pose = _seconds(lambda: range_image_to_points(top, E, incl_top, pose, frame), args.min_time)
    t_side = _seconds(lambda: range_image_to_points(side, E, incl_side), args.min_time)
    print(f"waymo TOP 64x2650           {t_top * 1e3:8.1f} ms/image  (baseline)")
    print(f"waymo TOP + pose compensat. {t_pose * 1e3:8.1f} ms/image  x{t_pose / t_top:.2f}")
    print(f"waymo 200x600 short range   {t_side * 1e3:8.1f} ms/image  x{t_side / t_top:.2f}")
    segment = 200 * 2 * (t_pose + 4 * t_side)
    print(f"waymo projected segment (200 frames, 5 lasers, 2 returns): {segment:.1f} s of conversion")

    scan = np.concatenate([rng.uniform(-80, 80, (120_000, 2)), rng.uniform(-3, 3, (120_000, 1)),
                           rng.random((120_000, 1))], axis=1).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "000000.bin"
        scan.tofile(path)
        t_read = _seconds(lambda: read_velodyne(path), args.min_time)
    center, size = np.array([8.7, -1.9, -0.7]), np.array([1.2, 0.5, 1.9])
    t_box = _seconds(lambda: in_box_mask(scan, center, size, -1.58, 0.1, 0.05), args.min_time)
    print(f"kitti read 120k-point scan  {t_read * 1e3:8.2f} ms  (baseline)")
    print(f"kitti in-box test per box   {t_box * 1e3:8.2f} ms  x{t_box / t_read:.2f}")


if __name__ == "__main__":
    main()
