"""Motion-library speed: milliseconds to make each kind's clip on the free body, and to load CMU clips.

Each figure is the best of --repeats. Printed with its ratio to two baselines measured in
the same run over the same number of frames, chunked as the library does: a full
`body.forward` pass (all vertex coordinates) and a heights-only pass (`body.heights`,
what grounding needs). Stance kinds cost the heights pass (the final grounding) plus
their IK; gaits also pose the foot vertices for the stance-foot solve; CMU kinds
retarget, resample and ground the window.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from timing import best_time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--kinds", default="", help="comma-separated kinds (default: all)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from motions.body import load_body_model
    from motions.clips import MotionClip, posed_vertices
    from motions.library import list_kinds, make_clip

    print("load average (1, 5, 15 min): " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    body = load_body_model("free")
    T = int(round(args.seconds * args.fps))
    rng = np.random.default_rng(0)
    clip = MotionClip(rng.normal(0, 0.2, (T, 72)), np.zeros((T, 3)), args.fps)
    full = best_time(lambda: [None for _ in posed_vertices(body, clip)], args.repeats)
    heights = best_time(lambda: clip.lowest_points(body), args.repeats)
    print(f"baseline over {T} frames ({body.num_vertices} vertices): body.forward {1e3 * full:.1f} ms, "
          f"heights only {1e3 * heights:.1f} ms (ratio full/heights {full / heights:.2f})")
    kinds = args.kinds.split(",") if args.kinds else list_kinds()
    procedural = []
    for kind in kinds:
        dt = best_time(lambda: make_clip(kind, seconds=args.seconds, fps=args.fps, seed=0, body=body), args.repeats)
        frames = make_clip(kind, seconds=args.seconds, fps=args.fps, seed=0, body=body).num_frames
        if not kind.startswith("cmu:"):
            procedural.append(dt)
        print(f"{kind:28s} frames={frames:5d} make_clip_ms={1e3 * dt:8.1f} ratio_vs_forward={dt / full:5.2f} "
              f"ratio_vs_heights={dt / heights:6.2f}")
    if procedural:
        print(f"procedural kinds: {len(procedural)}, mean make_clip {1e3 * np.mean(procedural):.1f} ms per "
              f"{args.seconds:g} s clip at {args.fps:g} fps, total {1e3 * np.sum(procedural):.0f} ms")


if __name__ == "__main__":
    main()
