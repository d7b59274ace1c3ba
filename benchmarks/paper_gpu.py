"""Paper-size LiDARCap on a GPU, in one run: the LiDARHuman26M-like simulation, the
paper configuration's four ablation variants (configs/study/ablation_paper.yaml), their
training frames/s and the evaluation table.

    python benchmarks/paper_gpu.py [--out DIR] [--set KEY=VALUE ...]

It is `lidarcap study ablation` with that config; the study's stage cache makes a second
run (or one after a cut-off) continue where it stopped. Without a CUDA device it says so
and runs on the CPU (only sensible with a smaller `--set train=...`, as the test does).
Prints one line per variant, `variant=<label> train_frames_per_s=<x> epochs=<n>` (frames
of the training windows per second of training, the first epoch left out as warm-up when
there are more), then the report's table; writes paper_gpu.json beside the report.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def train_frames_per_s(history: list[dict]) -> float:
    """Training-window frames (T = 16 each) per second, the first epoch left out when
    there are others (it holds the warm-up: kernel selection, caches)."""
    rows = history[1:] if len(history) > 1 else history
    return 16.0 * sum(r["train_windows"] for r in rows) / sum(r["seconds"] for r in rows)


def main(argv: list[str] | None = None) -> int:
    import torch

    from common.atomic import write_text
    from common.config import parse_overrides
    from common.errors import InputError
    from lidarcap.studies import run_study

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs/study/ablation_paper.yaml"), help="ablation study config")
    ap.add_argument("--out", default=os.environ.get("OUT", "runs") + "/paper-gpu", help="study output folder")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="study-config override")
    args = ap.parse_args(argv)
    if torch.cuda.is_available():
        print(f"device: {torch.cuda.get_device_name(0)}, torch {torch.__version__}", flush=True)
    else:
        print("device: no CUDA device, running on the CPU", flush=True)
    started = time.perf_counter()
    try:
        report = run_study("ablation", args.config, {"out": args.out, "progress": False,
                                                     **parse_overrides(args.set)})
    except InputError as exc:     # a config error too: it names the file and key
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = {}
    # Finished stages only (an interrupted earlier run may have left a scratch folder).
    for stage in sorted(p.parent for p in Path(args.out, "stages").glob("train-variant-*/result.json")):
        res = json.loads((stage / "result.json").read_text())
        label = stage.name.removeprefix("train-").rsplit("-", 1)[0]
        rows[label] = {"train_frames_per_s": train_frames_per_s(res["history"]), "epochs": len(res["history"]),
                       "train_seconds": res.get("seconds")}
        print(f"variant={label} train_frames_per_s={rows[label]['train_frames_per_s']:.0f} "
              f"epochs={rows[label]['epochs']}", flush=True)
    print(report.read_text())
    summary = {"device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu",
               "wall_seconds": time.perf_counter() - started, "variants": rows,
               "metrics": json.loads((report.parent / "ablation.json").read_text())}
    write_text(report.parent / "paper_gpu.json", json.dumps(summary, indent=2) + "\n")
    print(f"wall_seconds={summary['wall_seconds']:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
