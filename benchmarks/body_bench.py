"""Body-model speed: frames/s of numpy and torch forward at batch 1, 64 and 1024 on the free body.

Prints each figure and its ratio to the numpy batch-1 baseline measured in the same run,
and for numpy the heights-only pass (`body.heights`, the vertical coordinate alone, as
grounding uses) against the full forward at the same batch. Torch batched LBS should
cost about 1 ms/frame or less on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch


def _rate(fn, frames: int, min_time: float) -> float:
    """Frames per second of the fastest call among those made within `min_time` (at least 3):
    other jobs share the cores, and the best call is the one they disturbed least."""
    fn()  # warm-up
    best, n, t_end = float("inf"), 0, time.perf_counter() + min_time
    while n < 3 or time.perf_counter() < t_end:
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
        n += 1
    return frames / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--body", default="free")
    ap.add_argument("--min-time", type=float, default=2.0, help="seconds per measurement")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from motions.body import _load_cached, load_body_model

    print("load average (1, 5, 15 min): " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    _load_cached.cache_clear()
    t0 = time.perf_counter()
    body = load_body_model(args.body)
    load_s = time.perf_counter() - t0
    print(f"body={body.name} vertices={body.num_vertices} faces={len(body.faces)} load_s={load_s:.3f}")

    rng = np.random.default_rng(0)
    results = {}
    for batch in (1, 64, 1024):
        pose = rng.normal(0, 0.3, (batch, 72))
        results[("numpy", batch)] = _rate(lambda: body.forward(pose), batch, args.min_time)
        results[("numpy-heights", batch)] = _rate(lambda: body.heights(pose), batch, args.min_time)
        tb = body.torch_module()
        tp = torch.as_tensor(pose, dtype=torch.float32)
        with torch.no_grad():
            results[("torch", batch)] = _rate(lambda: tb(tp), batch, args.min_time)
    base = results[("numpy", 1)]
    for (backend, batch), fps in results.items():
        extra = (f" speedup_vs_full_forward={fps / results[('numpy', batch)]:5.2f}"
                 if backend == "numpy-heights" else "")
        print(f"{backend:13s} batch={batch:5d} frames_per_s={fps:10.1f} ms_per_frame={1000 / fps:7.3f} "
              f"ratio_vs_numpy_b1={fps / base:6.2f}{extra}")


if __name__ == "__main__":
    main()
