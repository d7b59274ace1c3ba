"""`lidarcap motions check KIND|FILE`: the plausibility report of a clip (and its synthetic IMU)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path



def motions_subparsers(subparsers) -> argparse._SubParsersAction:
    """The sub-verbs of `lidarcap motions`, shared by every module that adds one.

    argparse refuses a second parser of the same name, so a module finds the
    `motions` verb if another module already made it, and makes it otherwise.
    """
    parser = subparsers.choices.get("motions")
    if parser is None:
        parser = subparsers.add_parser("motions", help="motion clips: library, loaders, checks",
                                       description="Motion clips: the built-in library, loaders and checks.")
    for action in parser._actions:  # argparse keeps no public handle on a parser's subparsers
        if isinstance(action, argparse._SubParsersAction):
            return action
    sub = parser.add_subparsers(dest="motions_verb", metavar="VERB")
    sub.required = True
    return sub


def register(subparsers) -> None:
    p = motions_subparsers(subparsers).add_parser(
        "check", help="plausibility report of a clip (ground, skating, self-penetration, joint limits)",
        description="Check a motion clip on a body: ground penetration, foot skating, capsule "
                    "self-penetration (MuJoCo) and joint limits. Exits 0 when the clip passes, "
                    "1 when it fails, 2 on bad input.")
    p.add_argument("clip", metavar="KIND|FILE",
                   help="a library kind (see `lidarcap motions list`) or a clip file (BVH, AMASS .npz, saved clip)")
    p.add_argument("--body", default="free", help="'free' or an SMPL-format .pkl/.npz (default: free)")
    p.add_argument("--seconds", type=float, default=4.0, help="length of a generated library clip (default 4)")
    p.add_argument("--fps", type=float,
                   help="frame rate: a generated clip's (default 30); a file is resampled to it if given")
    p.add_argument("--seed", type=int, default=0, help="seed of a generated library clip (default 0)")
    p.add_argument("--config", type=Path, help="YAML with PlausibilityConfig thresholds")
    p.add_argument("--out", type=Path, help="write the report as JSON here")
    p.add_argument("--imu", type=Path, help="also write the synthetic IMU (acc, gyro, names, fps) to this .npz")
    p.set_defaults(func=_check)


def _summary(report: dict) -> str:
    cfg = report["config"]
    mark = lambda c: "PASS" if c["passed"] else "FAIL"  # noqa: E731
    g, c, s, p, j = (report[k] for k in ("ground_penetration", "ground_contact", "foot_skating",
                                          "self_penetration", "joint_limits"))
    lines = [f"clip: {report['clip']} ({report['frames']} frames at {report['fps']:g} fps)",
             f"  ground penetration  {mark(g)}  lowest vertex {g['min_height_m']:+.3f} m at frame "
             f"{g['worst_frame']} (tolerance {cfg['ground_tolerance']} m)",
             f"  ground contact      {mark(c)}  median lowest vertex {c['median_lowest_height_m']:.3f} m "
             f"(tolerance {cfg['float_tolerance']} m); grounded in {100 * c['grounded_fraction']:.0f}% of frames",
             f"  foot skating        {mark(s)}  {100 * s['skating_fraction']:.1f}% of {s['stance_frames']} "
             f"stance foot-frames above {cfg['skate_speed']} m/s (allowed {100 * cfg['skate_fraction']:.0f}%); "
             f"max {s['max_speed_m_s']:.2f} m/s"]
    if p["passed"]:
        lines.append(f"  self-penetration    PASS  no capsule axis more than {cfg['core_depth']} m inside another")
    else:
        lines.append(f"  self-penetration    FAIL  {p['frames']} frames; {p['worst_pair']} axis "
                     f"{p['max_core_depth_m']:.3f} m inside at frame {p['worst_frame']} "
                     f"(allowed {cfg['core_depth']} m)")
    if j["passed"]:
        lines.append(f"  joint limits        PASS  every joint within its range + {cfg['joint_limit_margin']}°")
    else:
        lines.append(f"  joint limits        FAIL  {len(j['violations'])} joint axes out of range:")
        for v in j["violations"][:5]:
            lines.append(f"    {v['joint']} {v['kind']} {v['axis']}: {v['worst_deg']:+.0f}° at frame "
                         f"{v['worst_frame']} (range {v['range_deg'][0]:+.0f}..{v['range_deg'][1]:+.0f}°, "
                         f"{v['frames']} frames)")
    lines.append(f"verdict: {'PASS' if report['passed'] else 'FAIL'}")
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    import numpy as np

    from common.atomic import atomic_path, write_text
    from common.config import load_config
    from motions.body import load_body_model
    from lidarcap.cli.motions import clip_from_arg
    from motions.imu import synthesize_imu
    from motions.mjcf import IMU_NAMES, build_humanoid
    from motions.plausibility import PlausibilityConfig, plausibility_report

    cfg = load_config(PlausibilityConfig, args.config) if args.config else PlausibilityConfig()
    body = load_body_model(args.body)
    clip = clip_from_arg(args, body)
    humanoid = build_humanoid(body, clip.betas, cfg.capsule_radius_percentile)
    report = plausibility_report(body, clip, cfg, humanoid=humanoid)
    print(_summary(report))
    if args.out:
        write_text(args.out, json.dumps(report, indent=2) + "\n")
        print(f"report: {args.out}")
    if args.imu:
        acc, gyro = synthesize_imu(body, clip, humanoid=humanoid)
        with atomic_path(args.imu) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, acc=acc, gyro=gyro, names=np.array(IMU_NAMES), fps=np.array(clip.fps))
        print(f"imu: {args.imu}")
    return 0 if report["passed"] else 1
