"""benchmarks/paper_gpu.py, the one-run GPU script, on the CPU at micro size: it runs the
four variants and prints each one's training frames/s as its log.csv gives it."""

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow(seconds=60)
@pytest.mark.timeout(600)
def test_paper_gpu_script_runs_the_variants_and_reports_frames_per_s(tmp_path):
    sets = ["train=" + str(ROOT / "configs/train/tiny.yaml"), "workers=1",
            "train_overrides={epochs: 2, batch_size: 2, best_on: val_loss}",
            "data.overrides.train={sequences: 2, frames: 16}", "data.overrides.test={sequences: 1, frames: 16}"]
    out = tmp_path / "gpu"
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks/paper_gpu.py"), "--out", str(out),
                          *[a for s in sets for a in ("--set", s)]], cwd=ROOT, capture_output=True, text=True,
                         timeout=560)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "no CUDA device" in run.stdout
    printed = dict(re.findall(r"variant=(\S+) train_frames_per_s=(\d+)", run.stdout))
    assert len(printed) == 4
    for label, fps in printed.items():
        (stage,) = out.glob(f"stages/train-{label}-*")
        with open(stage / "log.csv") as f:
            rows = list(csv.DictReader(f))
        assert len(rows) == 2
        # The second epoch only: the first is left out as warm-up.
        want = 16 * float(rows[1]["train_windows"]) / float(rows[1]["seconds"])
        assert abs(int(fps) - want) <= 0.5 + 1e-9, label
    summary = json.loads((out / "report/paper_gpu.json").read_text())
    assert summary["device"] == "cpu" and len(summary["metrics"]) == 4
    assert "| P++ / ST-GCN (full) |" in run.stdout


def test_paper_gpu_script_names_a_bad_override(tmp_path):
    run = subprocess.run([sys.executable, str(ROOT / "benchmarks/paper_gpu.py"), "--out", str(tmp_path / "gpu"),
                          "--set", "train_overrides={optim.lrr: 1.0}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2
    assert "optim.lrr" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "gpu").exists()
