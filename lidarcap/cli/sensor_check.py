"""`lidarcap data sensor-check`: real crops' points per person vs the simulated sensor."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    # `data` is created by lidarcap.cli.data, listed before this module in VERB_MODULES.
    data = subparsers.choices.get("data")
    if data is None:
        raise RuntimeError("lidarcap.cli.sensor_check must be registered after lidarcap.cli.data")
    verbs = next(a for a in data._actions if isinstance(a, argparse._SubParsersAction))
    from lidarcap.sensor_check import SENSORS

    p = verbs.add_parser("sensor-check", help="points per person vs distance: real crops against the simulator",
                         description="Simulate the real crops' sensor (HDL-64E for KITTI, Waymo TOP) scanning "
                                     "the free body at every real crop's distance and compare the point counts "
                                     "(binned medians). Writes sensor_check.json, sensor_check.md and "
                                     "points_vs_distance.png to --out.")
    p.add_argument("--real", required=True, type=Path, help="prepared crop file (lidarcap data prepare)")
    p.add_argument("--sensor", required=True, choices=SENSORS, help="sensor preset of the real data")
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--height", type=float, default=None,
                   help="sensor height above the ground, m (default: the file's sensor_height, else "
                        "1.73 for the HDL-64E and 2.18 for Waymo TOP)")
    p.add_argument("--draws", type=int, default=8, help="simulated scans per real crop (default 8)")
    p.add_argument("--bin", type=float, default=2.0, help="distance bin width, m (default 2)")
    p.add_argument("--azimuth", type=float, nargs=2, default=(-40.0, 40.0), metavar=("LO", "HI"),
                   help="bearing range of the simulated person, deg from the sensor's +x (default -40 40)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from lidarcap.sensor_check import sensor_check

    res = sensor_check(args.real, args.sensor, args.out, height=args.height, draws=args.draws, bin_m=args.bin,
                       seed=args.seed, azimuth_deg=tuple(args.azimuth), progress=not args.quiet)
    print(res.table)
    print(f"wrote {', '.join(str(p) for p in res.files)}")
    return 0
