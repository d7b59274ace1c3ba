"""Motion-library speed: seconds to make each kind's clip on the free body, and to load CMU clips.

Prints each time, and its ratio to the baseline measured in the same run: one plain
`body.forward` over the same number of frames (chunked as the library does). Stance
kinds cost about one such pass (the final grounding), gaits about two (the stance-foot
solve poses the body once more), CMU kinds one (on the resampled window).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--kinds", default="", help="comma-separated kinds (default: all)")
    args = ap.parse_args()

    from motions.body import load_body_model
    from motions.clips import MotionClip
    from motions.library import list_kinds, make_clip

    body = load_body_model("free")
    T = int(round(args.seconds * args.fps))
    rng = np.random.default_rng(0)
    clip = MotionClip(rng.normal(0, 0.2, (T, 72)), np.zeros((T, 3)), args.fps)
    t0 = time.perf_counter()
    clip.lowest_points(body)
    base = time.perf_counter() - t0
    print(f"baseline: body.forward over {T} frames ({body.num_vertices} vertices) {base:.2f} s")
    kinds = args.kinds.split(",") if args.kinds else list_kinds()
    for kind in kinds:
        t0 = time.perf_counter()
        c = make_clip(kind, seconds=args.seconds, fps=args.fps, seed=0, body=body)
        dt = time.perf_counter() - t0
        print(f"{kind:28s} frames={c.num_frames:5d} seconds={dt:6.2f} ratio_vs_forward={dt / base:5.2f}")


if __name__ == "__main__":
    main()
