"""Body-model speed: frames/s of numpy and torch forward at batch 1 and 1024 on the free body.

Prints each figure and its ratio to the numpy batch-1 baseline measured in the same run.
Torch batched LBS should cost about 1 ms/frame or less on 2 cores.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def _rate(fn, frames: int, min_time: float) -> float:
    fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= min_time:
            return n * frames / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--body", default="free")
    ap.add_argument("--min-time", type=float, default=2.0, help="seconds per measurement")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from motions.body import _load_cached, load_body_model

    _load_cached.cache_clear()
    t0 = time.perf_counter()
    body = load_body_model(args.body)
    load_s = time.perf_counter() - t0
    print(f"body={body.name} vertices={body.num_vertices} faces={len(body.faces)} load_s={load_s:.3f}")

    rng = np.random.default_rng(0)
    results = {}
    for batch in (1, 1024):
        pose = rng.normal(0, 0.3, (batch, 72))
        results[("numpy", batch)] = _rate(lambda: body.forward(pose), batch, args.min_time)
        tb = body.torch_module()
        tp = torch.as_tensor(pose, dtype=torch.float32)
        with torch.no_grad():
            results[("torch", batch)] = _rate(lambda: tb(tp), batch, args.min_time)
    base = results[("numpy", 1)]
    for (backend, batch), fps in results.items():
        print(f"{backend:5s} batch={batch:5d} frames_per_s={fps:10.1f} ms_per_frame={1000 / fps:7.3f} "
              f"ratio_vs_numpy_b1={fps / base:6.2f}")


if __name__ == "__main__":
    main()
