"""The four studies on micro configs: they run from a config, reuse cached stages and
report what their stages computed."""

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from lidarcap.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
TRAIN = {"epochs": 1, "batch_size": 2}


@pytest.fixture(scope="module")
def micro_sim(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("studies")
    cfg = yaml.safe_load((ROOT / "configs/simulate/demo_source.yaml").read_text())
    cfg.update(train={"sequences": 2, "frames": 16}, test={"sequences": 1, "frames": 16})
    cfg["output"]["summary_scans"] = 0
    path = tmp / "sim.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return tmp, path


def _study(tmp: Path, kind: str, **cfg) -> Path:
    base = yaml.safe_load((ROOT / "configs/study" / f"{kind}.yaml").read_text())
    base.update(out=str(tmp / kind), progress=False, train=str(ROOT / "configs/train/tiny.yaml"), **cfg)
    path = tmp / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def _stage_results(folder: Path, prefix: str) -> dict[str, dict]:
    return {p.name.rsplit("-", 1)[0]: json.loads((p / "result.json").read_text())
            for p in (folder / "stages").glob(f"{prefix}*")}


@pytest.mark.slow
def test_sensor_matrix_holds_each_cross_evaluation(micro_sim, capsys):
    tmp, sim = micro_sim
    cfg = _study(tmp, "sensors", simulate=str(sim), sensors=["ouster-os1-128", "velodyne-hdl-64e"],
                 train_overrides=TRAIN)
    assert cli_main(["study", "sensors", "--config", str(cfg)]) == 0
    rep = tmp / "sensors" / "report"
    m = json.loads((rep / "sensor_matrix.json").read_text())
    evals = _stage_results(tmp / "sensors", "eval-")
    for i, a in enumerate(m["sensors"]):
        for j, b in enumerate(m["sensors"]):
            key = f"eval-{a}-on-{b}".replace("ouster-os1-128", "ouster-os1-128")
            assert m["mpjpe"][i][j] == pytest.approx(evals[key]["unpadded"]["mpjpe"])
    assert (rep / "sensor_matrix.png").stat().st_size > 5000
    # Different sensors give different data: the two simulate stages differ.
    sims = _stage_results(tmp / "sensors", "simulate-")
    assert {s["sensor"] for s in sims.values()} == set(m["sensors"])


@pytest.mark.slow
def test_fraction_distance_and_ablation_studies(micro_sim):
    tmp, sim = micro_sim
    dom = {"simulate": str(sim)}
    frac = _study(tmp, "fraction", source=dom, target=dom, fractions=[0.5, 1.0],
                  train_overrides={**TRAIN, "data.fraction_unit": "window"})
    assert cli_main(["study", "fraction", "--config", str(frac)]) == 0
    res = json.loads((tmp / "fraction/report/fraction.json").read_text())
    assert len(res["scratch"]) == len(res["pretrain + finetune"]) == 2
    runs = _stage_results(tmp / "fraction", "train-")
    # Half the windows, then all of them (2 training sequences × 16 frames = 2 windows).
    assert [r["history"][0]["train_windows"] for r in (runs["train-scratch-0.5"], runs["train-scratch-1"])] == [1, 2]
    # finetune_overrides reach the fine-tuning runs only.
    lr = {k: yaml.safe_load(Path(r["checkpoint"]).with_name("config.yaml").read_text())["optim"]["lr"]
          for k, r in runs.items()}
    assert lr["train-finetune-1"] == lr["train-finetune-0.5"] == 1e-4
    assert lr["train-scratch-1"] == lr["train-pretrain"] != 1e-4
    # Source and target are the same simulation here: one cached stage serves both.
    assert len(_stage_results(tmp / "fraction", "simulate-")) == 2
    assert len({r["folder"] for r in _stage_results(tmp / "fraction", "simulate-").values()}) == 2

    dist = _study(tmp, "distance", data=dom, train_overrides=TRAIN)
    assert cli_main(["study", "distance", "--config", str(dist)]) == 0
    text = (tmp / "distance/report/report.md").read_text()
    assert "| distance (m) | frames | median points | MPJPE (mm) | PA-MPJPE (mm) |" in text
    assert (tmp / "distance/report/distance.png").is_file()

    abl = _study(tmp, "ablation", data=dom, variants={"full": TRAIN, "gru only": {**TRAIN, "model.temporal": "gru_only"}})
    assert cli_main(["study", "ablation", "--config", str(abl)]) == 0
    rows = json.loads((tmp / "ablation/report/ablation.json").read_text())
    assert set(rows) == {"full", "gru only"} and rows["full"] != rows["gru only"]
    assert np.isfinite(rows["gru only"]["mpjpe"])
