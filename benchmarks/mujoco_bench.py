"""MuJoCo humanoid costs: MJCF build, synthetic IMU and plausibility report per frame.

Each per-frame figure is printed with its ratio to the body's own forward pass
(skinning the same frames), measured in the same run as the baseline.
"""

from __future__ import annotations

import argparse

import numpy as np

from timing import best_time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--body", default="free", help="'free' or an SMPL-format .pkl/.npz")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from motions.body import load_body_model
    from motions.clips import MotionClip, posed_vertices
    from motions.imu import synthesize_imu
    from motions.mjcf import build_humanoid
    from motions.plausibility import plausibility_report

    body = load_body_model(args.body)
    rng = np.random.default_rng(0)
    t = np.arange(args.frames) / args.fps
    pose = 0.3 * np.sin(2 * np.pi * rng.uniform(0.3, 1.0, 72) * t[:, None] + rng.uniform(0, 6, 72))
    clip = MotionClip(pose, np.stack([0 * t, 0 * t, 1.2 * t], -1), args.fps).ground(body)

    build = best_time(lambda: build_humanoid(body), args.repeats)
    humanoid = build_humanoid(body)
    skin = best_time(lambda: [None for _ in posed_vertices(body, clip)], args.repeats) / args.frames
    imu = best_time(lambda: synthesize_imu(body, clip, humanoid=humanoid), args.repeats) / args.frames
    report = best_time(lambda: plausibility_report(body, clip, humanoid=humanoid), args.repeats) / args.frames

    print(f"body: {body.name} ({body.num_vertices} vertices), clip: {args.frames} frames")
    print(f"MJCF build (fit capsules, compile): {1e3 * build:.1f} ms")
    print(f"baseline body.forward:   {1e3 * skin:.3f} ms/frame  (1.00x)")
    print(f"synthesize_imu:          {1e3 * imu:.3f} ms/frame  ({imu / skin:.2f}x)")
    print(f"plausibility_report:     {1e3 * report:.3f} ms/frame  ({report / skin:.2f}x)")


if __name__ == "__main__":
    main()
