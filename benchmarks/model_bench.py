"""LiDARCap model components at the paper configuration: frames/s, forward and forward+backward.

Batch 8 windows x T = 16 frames x 512 points (128 frames per call), person-sized
clouds padded to 512 with the official repeat rule. Timed in one run, each row
against the plain PointNet encoder (the baseline) measured in the same process:

  pointnet     plain PointNet encoder (shared MLP + max-pool), the baseline
  pointnet2    PointNet++ encoder alone (FPS + ball query + 3 set abstractions)
  sampling     FPS and ball query of both levels only (no MLPs)
  gru_only     full model, the "P++ w/o ST-GCN" variant
  lidarcap     full model (encoder, biGRU, ST-GCN, body layer)

Forward is eval mode under inference_mode; forward+backward is train mode with
the loss (full models) or a mean-square of the features (encoders), without the
optimiser step. Each malloc/precision variant runs in a fresh process, since the
glibc settings MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=100000000000 (performance.md)
only apply from process start. The goal: inference >= 50 frames/s on 2 cores.

On a shared machine, OpenMP threads stall at every op's barrier while the other core
runs someone else's work; frames per CPU second (one thread) and --procs 2 with one
thread each are the figures that survive that.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
B, T, N = 8, 16, 512
GOAL_FPS = 50.0
TUNED_MALLOC = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": "100000000000"}


def _median_time(fn, min_time: float, warmup: int = 1) -> tuple[float, float]:
    """Median wall seconds and median process CPU seconds per call.

    CPU time is the contention-robust figure on a shared machine: with one thread it
    is the compute a call needs whatever else runs; with more threads it also counts
    OpenMP spin-waiting.
    """
    for _ in range(warmup):
        fn()
    wall: list[float] = []
    cpu: list[float] = []
    start = time.perf_counter()
    while len(wall) < 3 or time.perf_counter() - start < min_time:
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return sorted(wall)[len(wall) // 2], sorted(cpu)[len(cpu) // 2]


def _rates(fn, min_time: float) -> tuple[float, float]:
    """(frames per wall second, frames per CPU second)."""
    w, c = _median_time(fn, min_time)
    return B * T / w, B * T / c


def _clouds(seed: int = 0):
    """(B, T, N, 3) crops of the free body's surface, 30-450 points each, fixed to 512."""
    import numpy as np

    from motions.body import load_body_model
    from common.layout import fix_points_num

    rng = np.random.default_rng(seed)
    body = load_body_model("free")
    pose = rng.normal(0, 0.2, (B * T, 72))
    verts = body.forward(pose).vertices
    frames = []
    for v in verts:
        front = v[v[:, 2] > np.median(v[:, 2])]   # roughly the half a sensor would see
        keep = front[rng.choice(len(front), int(rng.integers(30, 450)), replace=False)]
        frames.append(fix_points_num(keep - v.mean(0), rng))
    return np.stack(frames).reshape(B, T, N, 3)


def measure(bf16: bool, threads: int, min_time: float, rows: list[str], backward: bool) -> dict:
    import torch

    from motions.body import load_body_model
    from train.losses import LossConfig, lidarcap_loss
    from train.model import LiDARCap, LiDARCapConfig
    from train.pointnet2 import PointNet2Encoder, PointNetEncoder, ball_query, farthest_point_sample, gather_points

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    pts = torch.tensor(_clouds(), dtype=torch.float32)
    flat = pts.reshape(B * T, N, 3)
    body = load_body_model("free").torch_module()
    amp = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if bf16 else (lambda: torch.autocast("cpu", enabled=False))
    batch = {"points": pts, "rotmats": torch.eye(3).expand(B, T, 24, 3, 3).contiguous(),
             "joints": torch.randn(B, T, 24, 3) * 0.3}

    def sampling():
        c1 = gather_points(flat, farthest_point_sample(flat, 256))
        ball_query(flat, c1, 0.2, 32)
        c2 = gather_points(c1, farthest_point_sample(c1, 128))
        ball_query(c1, c2, 0.4, 32)

    models = {
        "pointnet": (PointNetEncoder(), True),
        "pointnet2": (PointNet2Encoder(), True),
        "gru_only": (LiDARCap(LiDARCapConfig(temporal="gru_only"), body), False),
        "lidarcap": (LiDARCap(LiDARCapConfig(), body), False),
    }
    out: dict = {"bf16": bf16, "threads": threads}
    for name in rows:
        if name == "sampling":
            with torch.inference_mode():
                out[name] = {"fwd": _rates(sampling, min_time)}
            continue
        model, is_encoder = models[name]
        x = flat if is_encoder else pts

        def forward():
            with torch.inference_mode(), amp():
                model(x)

        def forward_backward():
            with amp():
                y = model(x)
                if is_encoder:
                    loss = y.float().square().mean()
                else:
                    loss = lidarcap_loss(LossConfig(), {k: v.float() for k, v in y.items()}, batch)[0]
            model.zero_grad(set_to_none=True)
            loss.backward()

        model.eval()
        res = {"fwd": _rates(forward, min_time)}
        if backward:
            model.train()
            res["fwd_bwd"] = _rates(forward_backward, min_time)
        out[name] = res
    # Peak resident memory of this process (KiB on Linux).
    out["peak_rss_gib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
    return out


def _children(args: argparse.Namespace, bf16: bool, tuned: bool) -> dict:
    """Run `args.procs` measuring processes at once; their frame rates add up."""
    cmd = [sys.executable, __file__, "--child", str(int(bf16)), "--threads", str(args.threads),
           "--min-time", str(args.min_time), "--rows", *args.rows] + (["--forward-only"] if args.forward_only else [])
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for k in TUNED_MALLOC:
        env.pop(k, None)
    if tuned:
        env.update(TUNED_MALLOC)
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
             for _ in range(args.procs)]
    results = []
    for p in procs:
        stdout, stderr = p.communicate()
        if p.returncode:
            raise SystemExit(f"benchmark child failed (exit {p.returncode}; -9 is usually the "
                             f"out-of-memory killer):\n{stderr}")
        results.append(json.loads(stdout.strip().splitlines()[-1]))
    total = results[0]
    total["peak_rss_gib"] = [r["peak_rss_gib"] for r in results]
    for r in results[1:]:
        for name in args.rows:
            for k, v in r[name].items():
                total[name][k] = [a + b for a, b in zip(total[name][k], v)]
    return total


ROWS = ("pointnet", "pointnet2", "sampling", "gru_only", "lidarcap")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2, help="CPU threads (default 2)")
    ap.add_argument("--min-time", type=float, default=4.0, help="seconds per measurement (default 4)")
    ap.add_argument("--procs", type=int, default=1,
                    help="measuring processes run at once, rates summed (e.g. --threads 1 --procs 2: "
                         "two cores without OpenMP; the rows run in step only roughly)")
    ap.add_argument("--rows", nargs="+", choices=ROWS, default=list(ROWS), help="what to time")
    ap.add_argument("--variants", nargs="+", default=["default", "malloc", "malloc+bf16"],
                    choices=["default", "malloc", "bf16", "malloc+bf16"])
    ap.add_argument("--forward-only", action="store_true", help="skip forward+backward (less memory)")
    ap.add_argument("--child", type=int, choices=[0, 1], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(measure(bool(args.child), args.threads, args.min_time, args.rows,
                                 not args.forward_only)))
        return
    if "pointnet" not in args.rows:
        args.rows = ["pointnet", *args.rows]   # the baseline of every ratio

    import torch

    from train.pointnet2 import fused_linear_supported

    load0 = os.getloadavg()[0]
    print(f"LiDARCap model, {B} x {T} frames x {N} points per call, {args.procs} process(es) x "
          f"{args.threads} thread(s), "
          f"torch {torch.__version__}, load average {load0:.2f} at start")
    for variant in args.variants:
        if "bf16" in variant and not fused_linear_supported(torch.bfloat16):
            # torch would emulate the bfloat16 products (a Linear was ~10x slower than float32
            # on a Zen 1), and amp runs float32 on such a CPU anyway (train.device.autocast).
            print(f"\n[{variant}] skipped: oneDNN has no bfloat16 matrix product on this CPU "
                  f"({torch.backends.cpu.get_cpu_capability()})")
            continue
        r = _children(args, bf16="bf16" in variant, tuned="malloc" in variant)
        base = r["pointnet"]
        print(f"\n[{variant}] frames per wall second (x the PointNet baseline of this run); "
              f"frames per CPU second in brackets")
        print(f"  {'':10s} {'forward':>30s} {'forward+backward':>30s}")
        for name in args.rows:
            cells = []
            for k in ("fwd", "fwd_bwd"):
                v = r[name].get(k)
                cells.append("-" if v is None else f"{v[0]:7.1f} ({v[0] / base[k][0]:5.2f}x) [{v[1]:7.1f}]")
            print(f"  {name:10s} {cells[0]:>30s} {cells[1]:>30s}")
        print(f"  peak memory per process: {', '.join(f'{g:.1f}' for g in r['peak_rss_gib'])} GiB")
        if "lidarcap" in r:
            fps = r["lidarcap"]["fwd"][0]
            verdict = "meets" if fps >= GOAL_FPS else "misses"
            print(f"  full model inference {fps:.1f} frames/s wall: {verdict} the {GOAL_FPS:.0f} frames/s goal")
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end (other work on the machine depresses the figures)")


if __name__ == "__main__":
    main()
