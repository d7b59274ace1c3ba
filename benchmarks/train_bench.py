"""LiDARCap speed with the paper configuration: training and inference frames/s.

Each CPU variant runs in a fresh process (malloc settings only take effect there)
and is compared with the plain float32 baseline measured in the same run:

  baseline     float32, glibc malloc defaults
  malloc       float32, no heap trimming / no mmap (train.device.tune_glibc_malloc)
  malloc+bf16  as malloc, with bfloat16 autocast (where oneDNN runs bfloat16)

Inference is timed on windows of T = 16 frames × 512 points, at batch 1 (one window
at a time, as a live 10 Hz stream would be processed) and batch 8; training on one
optimiser step of batch 8 windows (loss and backward included). The goal is
inference at ≥ 50 frames/s on 2 cores (5× the 10 Hz sensor). On a CUDA machine the
same model is also timed on the GPU (float32 and float16 autocast).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_FPS = 50.0
T, N = 16, 512


def _time(fn, min_time: float, warmup: int = 2) -> float:
    """Median seconds per call over at least `min_time` seconds (and 3 calls)."""
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    while len(times) < 3 or time.perf_counter() - start < min_time:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2]


def measure(device_name: str, amp: bool, tune: bool, threads: int, min_time: float, body: str) -> dict:
    import torch

    from motions.body import load_body_model
    from train.body_layer import SkeletonJoints
    from train.device import autocast, tune_glibc_malloc
    from train.losses import LossConfig, lidarcap_loss
    from train.model import LiDARCap, LiDARCapConfig

    torch.set_num_threads(threads)
    tuned = tune_glibc_malloc() if tune else False
    device = torch.device(device_name)
    torch.manual_seed(0)
    model = LiDARCap(LiDARCapConfig(), SkeletonJoints(load_body_model(body))).to(device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    out: dict = {"device": device_name, "amp": amp, "malloc_tuned": tuned, "threads": threads}

    model.eval()
    for b in (1, 8):
        x = torch.randn(b, T, N, 3, device=device) * 0.3

        def infer():
            with torch.inference_mode(), autocast(device, amp):
                model(x)
            sync()

        out[f"infer_b{b}_fps"] = b * T / _time(infer, min_time)

    model.train()
    b = 8
    opt = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-4)
    gt_rot = torch.eye(3, device=device).expand(b, T, 24, 3, 3).contiguous()
    batch = {"points": torch.randn(b, T, N, 3, device=device) * 0.3, "rotmats": gt_rot,
             "joints": torch.randn(b, T, 24, 3, device=device) * 0.3,
             "valid": torch.ones(b, T, dtype=torch.bool, device=device)}
    loss_cfg = LossConfig()

    def step():
        with autocast(device, amp):
            pred = model(batch["points"])
        total, _ = lidarcap_loss(loss_cfg, {k: v.float() for k, v in pred.items()}, batch)
        opt.zero_grad(set_to_none=True)
        total.backward()
        opt.step()
        sync()

    out["train_b8_fps"] = b * T / _time(step, min_time, warmup=1)
    return out


def _child(args: argparse.Namespace, device: str, amp: bool, tune: bool) -> dict:
    cmd = [sys.executable, __file__, "--child", device, str(int(amp)), str(int(tune)),
           "--threads", str(args.threads), "--min-time", str(args.min_time), "--body", args.body]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    if res.returncode:
        raise SystemExit(f"benchmark child failed:\n{res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2, help="CPU threads per process")
    ap.add_argument("--min-time", type=float, default=3.0, help="seconds per measurement")
    ap.add_argument("--body", default="free")
    ap.add_argument("--child", nargs=3, metavar=("DEVICE", "AMP", "TUNE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        device, amp, tune = args.child[0], bool(int(args.child[1])), bool(int(args.child[2]))
        print(json.dumps(measure(device, amp, tune, args.threads, args.min_time, args.body)))
        return

    import torch

    from train.pointnet2 import fused_linear_supported

    variants = [("baseline", "cpu", False, False), ("malloc", "cpu", False, True)]
    # Where oneDNN has no bfloat16 product, amp runs float32 (train.device.autocast): the row
    # would only repeat "malloc".
    cpu_bf16 = fused_linear_supported(torch.bfloat16)
    if cpu_bf16:
        variants.append(("malloc+bf16", "cpu", True, True))
    if torch.cuda.is_available():
        variants += [("cuda fp32", "cuda", False, True), ("cuda fp16", "cuda", True, True)]
    print(f"LiDARCap paper config, T={T} x {N} points, {args.threads} CPU threads, torch {torch.__version__}"
          + (f", GPU {torch.cuda.get_device_name()}" if torch.cuda.is_available() else ", no GPU"))
    # Other processes on the same cores slow multi-threaded torch down a lot: say how busy
    # the machine was, so that figures from a shared machine are read as such.
    load0 = os.getloadavg()[0]
    rows = [(name, _child(args, dev, amp, tune)) for name, dev, amp, tune in variants]
    print(f"load average (1 min) {load0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end, "
          f"{os.cpu_count()} CPUs")
    base = rows[0][1]
    keys = ("infer_b1_fps", "infer_b8_fps", "train_b8_fps")
    print(f"{'variant':12s} " + " ".join(f"{k:>22s}" for k in keys))
    for name, r in rows:
        cells = [f"{r[k]:9.1f} ({r[k] / base[k]:5.2f}x)" for k in keys]
        print(f"{name:12s} " + " ".join(f"{c:>22s}" for c in cells))
    if not cpu_bf16:
        print("malloc+bf16  skipped: oneDNN has no bfloat16 matrix product on this CPU "
              f"({torch.backends.cpu.get_cpu_capability()}), so amp runs float32 here")
    cpu_best = max(r["infer_b1_fps"] for name, r in rows if r["device"] == "cpu")
    verdict = "meets" if cpu_best >= GOAL_FPS else "misses"
    print(f"CPU inference, one window at a time: best {cpu_best:.1f} frames/s, {verdict} the goal of "
          f"{GOAL_FPS:.0f} frames/s ({cpu_best / 10:.1f}x the 10 Hz sensor)")


if __name__ == "__main__":
    main()
