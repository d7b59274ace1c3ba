"""The four studies on micro configs: they run from a config, reuse cached stages and
report what their stages computed."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from lidarcap.cli import main as cli_main
from tests.lidarcap.test_pipeline import saved_prediction_summary

ROOT = Path(__file__).resolve().parents[2]
# best_on: val_loss as in configs/study/*.yaml (tiny.yaml's val_mpjpe is refused in a study).
TRAIN = {"epochs": 1, "batch_size": 2, "best_on": "val_loss"}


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
    base.update({"out": str(tmp / kind), "progress": False, "train": str(ROOT / "configs/train/tiny.yaml"), **cfg})
    path = tmp / f"{kind}.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def _stage_results(folder: Path, prefix: str) -> dict[str, dict]:
    return {p.name.rsplit("-", 1)[0]: json.loads((p / "result.json").read_text())
            for p in (folder / "stages").glob(f"{prefix}*")}


def _bin_of_label(label: str) -> tuple[float, float]:
    """[lo, hi) of an evaluation bin label: '<14 m', '14-17 m' or '>=26 m'."""
    text = label.removesuffix(" m")
    if text.startswith("<"):
        return 0.0, float(text[1:])
    if text.startswith(">="):
        return float(text[2:]), np.inf
    lo, hi = text.split("-")
    return float(lo), float(hi)


def _check_distance_table(text: str, folder: Path) -> None:
    """Each row of the distance study's table, by hand: the test file's real frames in the
    bin, their median raw point count, and MPJPE / PA-MPJPE of those frames' predictions."""
    (data,) = _stage_results(folder, "simulate-").values()
    with h5py.File(Path(data["files"]["test"]), "r") as h5:
        real = ~h5["is_pad"][()]
        dist = h5["distance"][()][real]
        # Raw points per frame when the file keeps them, else the kept count.
        n = np.diff(h5["raw_points_offsets"][()]) if "raw_points_offsets" in h5 else h5["points_num"][()]
        counts = n[real]
    (ev,) = _stage_results(folder, "eval-").values()
    with np.load(ev["predictions"]) as z:
        pred_dist = z["distance"][z["valid"].astype(bool)]
    np.testing.assert_allclose(np.sort(pred_dist), np.sort(dist))
    rows = [line.strip("|").split("|") for line in text.splitlines()
            if line.startswith("| ") and line.split("|")[1].strip().endswith(" m")]
    assert rows and sum(int(r[1]) for r in rows) == len(dist)
    for label, frames, median, mpjpe, pa in rows:
        lo, hi = _bin_of_label(label.strip())
        sel = (dist >= lo) & (dist < hi)
        assert int(frames) == sel.sum() > 0, label
        assert float(median) == pytest.approx(np.median(counts[sel]), abs=0.5), label
        want = saved_prediction_summary(ev["predictions"], np.flatnonzero((pred_dist >= lo) & (pred_dist < hi)))
        assert float(mpjpe) == pytest.approx(want["mpjpe"], abs=0.05 + 1e-9), label
        assert float(pa) == pytest.approx(want["pa_mpjpe"], abs=0.05 + 1e-9), label


BAD = {"optim.lrr": 1e-3}
SPLITS = {"train": ["a.hdf5"], "test": ["b.hdf5"]}


@pytest.mark.parametrize("kind, changes, named", [
    # Each a study's last stage config: checked before its first simulation all the same.
    ("sensors", lambda dom: {"train_overrides": {**TRAIN, **BAD}}, ["train:", "optim.lrr"]),
    ("distance", lambda dom: {"train_overrides": {**TRAIN, **BAD}}, ["train:", "optim.lrr"]),
    ("fraction", lambda dom: {"finetune_overrides": BAD}, ["finetune_overrides:", "optim.lrr"]),
    ("fraction", lambda dom: {"target": {**dom, "overrides": {"scene.placment": {}}}}, ["target:", "scene.placment"]),
    ("ablation", lambda dom: {"variants": {"full": {}, "bad": BAD}}, ["variants.bad:", "optim.lrr"]),
    ("sensors", lambda dom: {"simulate": "missing.yaml"},
     ["simulate (sensor ouster-os1-128):", "missing.yaml: config file not found"]),
    # Settings a study's stages would ignore.
    ("distance", lambda dom: {"train_overrides": {"epochs": 1}}, ["train:", "'best_on'", "validation"]),
    ("ablation", lambda dom: {"train_overrides": {**TRAIN, "data.fraction": 0.5}}, ["'data.fraction'"]),
    ("distance", lambda dom: {"data": SPLITS, "workers": 2}, ["'workers'", "no domain is simulated"]),
    ("fraction", lambda dom: {"source": SPLITS, "target": SPLITS, "workers": 2},
     ["'workers'", "no domain is simulated"]),
])
def test_every_stage_config_is_checked_before_any_stage_runs(micro_sim, tmp_path, capsys, kind, changes, named):
    _, sim = micro_sim
    dom = {"simulate": str(sim)}
    base = {"sensors": {"simulate": str(sim), "sensors": ["ouster-os1-128", "velodyne-hdl-64e"],
                        "train_overrides": TRAIN},
            "distance": {"data": dom, "train_overrides": TRAIN},
            "fraction": {"source": dom, "target": dom, "train_overrides": TRAIN},
            "ablation": {"data": dom, "variants": {"full": TRAIN}}}[kind]
    path = _study(tmp_path, kind, **{**base, **changes(dom)})
    assert cli_main(["study", kind, "--config", str(path)]) == 2
    err = capsys.readouterr().err
    for text in named:
        assert text in err
    # Nothing ran: no output folder.
    assert not (tmp_path / kind).exists()


@pytest.mark.slow
def test_sensor_matrix_holds_each_cross_evaluation(micro_sim, capsys):
    tmp, sim = micro_sim
    cfg = _study(tmp, "sensors", simulate=str(sim), sensors=["ouster-os1-128", "velodyne-hdl-64e"],
                 train_overrides=TRAIN)
    assert cli_main(["study", "sensors", "--config", str(cfg)]) == 0
    rep = tmp / "sensors" / "report"
    m = json.loads((rep / "sensor_matrix.json").read_text())
    evals = _stage_results(tmp / "sensors", "eval-")
    # Each cell is the MPJPE of that evaluation's saved predictions, by the plain loops.
    for i, a in enumerate(m["sensors"]):
        for j, b in enumerate(m["sensors"]):
            pred = evals[f"eval-{a}-on-{b}"]["predictions"]
            assert m["mpjpe"][i][j] == pytest.approx(saved_prediction_summary(pred)["mpjpe"], rel=1e-6)
    assert (rep / "sensor_matrix.png").stat().st_size > 5000
    # Different sensors give different data: one simulate stage per sensor, and one per
    # mixture row (a mixture config names its sensors).
    sims = _stage_results(tmp / "sensors", "simulate-")
    single = {s["sensor"] for s in sims.values() if isinstance(s["sensor"], str)}
    mixtures = sorted(sorted(s["sensor"]["mixture"]) for s in sims.values() if isinstance(s["sensor"], dict))
    assert single == set(m["sensors"])
    assert mixtures == sorted(sorted(used) for used in m["mixtures"].values())


@pytest.mark.slow
def test_fraction_distance_and_ablation_studies(micro_sim):
    tmp, sim = micro_sim
    dom = {"simulate": str(sim)}
    frac = _study(tmp, "fraction", source=dom, target=dom, fractions=[0.5, 1.0],
                  train_overrides={**TRAIN, "data.fraction_unit": "window"})
    assert cli_main(["study", "fraction", "--config", str(frac)]) == 0
    res = json.loads((tmp / "fraction/report/fraction.json").read_text())
    assert len(res["scratch"]) == len(res["pretrain + finetune"]) == 2
    evals = _stage_results(tmp / "fraction", "eval-")
    for k, f in enumerate(("0.5", "1")):
        for kind, row in (("finetune", "pretrain + finetune"), ("scratch", "scratch")):
            want = saved_prediction_summary(evals[f"eval-{kind}-{f}"]["predictions"])["mpjpe"]
            assert res[row][k] == pytest.approx(want, rel=1e-6), (kind, f)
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
    _check_distance_table(text, tmp / "distance")

    abl = _study(tmp, "ablation", data=dom, variants={"full": TRAIN, "gru only": {**TRAIN, "model.temporal": "gru_only"}})
    assert cli_main(["study", "ablation", "--config", str(abl)]) == 0
    rows = json.loads((tmp / "ablation/report/ablation.json").read_text())
    assert set(rows) == {"full", "gru only"} and rows["full"] != rows["gru only"]
    evals = _stage_results(tmp / "ablation", "eval-")
    for label, slug in (("full", "full"), ("gru only", "gru-only")):
        want = saved_prediction_summary(evals[f"eval-variant-{slug}"]["predictions"])
        for key in ("mpjpe", "pa_mpjpe", "pck_0.3", "pck_0.5", "pve"):
            assert rows[label][key] == pytest.approx(want[key], rel=1e-6), (label, key)


@pytest.mark.slow(seconds=60)
def test_ablation_grid_reports_seed_statistics_and_the_ordering(micro_sim):
    tmp, sim = micro_sim
    variants = {"full": {}, "gru only": {"model.temporal": "gru_only"}}
    cfg = _study(tmp, "ablation", data={"simulate": str(sim)}, variants=variants, train_overrides=TRAIN,
                 out=str(tmp / "grid"), seeds=[0, 1], fractions=[0.5, 1.0],
                 train={"micro": str(ROOT / "configs/train/micro.yaml"), "tiny": str(ROOT / "configs/train/tiny.yaml")})
    assert cli_main(["study", "ablation", "--config", str(cfg)]) == 0
    res = json.loads((tmp / "grid/report/ablation.json").read_text())
    evals = _stage_results(tmp / "grid", "eval-")
    assert len(res["cells"]) == len(evals) == 2 * 2 * 2 * 2
    # Each cell is its evaluation's saved predictions, scored by the plain loops; a seed is
    # a different training (different weights, different kept sequence at half the data).
    per = {}
    for c in res["cells"]:
        slug = {"full": "full", "gru only": "gru-only"}[c["variant"]]
        ev = evals[f"eval-variant-{slug}-{c['model']}-f{c['fraction']:g}-s{c['seed']}"]
        want = saved_prediction_summary(ev["predictions"])
        assert c["metrics"]["mpjpe"] == pytest.approx(want["mpjpe"], rel=1e-6)
        per.setdefault((c["model"], c["fraction"], c["variant"]), []).append(want)
    assert {c["windows"] for c in res["cells"]} == {1, 2}
    text = (tmp / "grid/report/report.md").read_text()
    for (model, fraction, variant), ms in per.items():
        assert len(ms) == 2 and ms[0]["mpjpe"] != ms[1]["mpjpe"]
        for key in ("mpjpe", "pa_mpjpe", "accel"):
            v = [m[key] for m in ms]
            mean, sd = (v[0] + v[1]) / 2, abs(v[0] - v[1]) / 2 ** 0.5
            assert f"{mean:.1f} ± {sd:.1f}" in text, (model, fraction, variant, key)
    # The rank of the first variant, by the seed means.
    for s in res["summary"]:
        full = np.mean([m["mpjpe"] for m in per[(s["model"], s["fraction"], "full")]])
        gru = np.mean([m["mpjpe"] for m in per[(s["model"], s["fraction"], "gru only")]])
        assert s["ranks"]["mpjpe"]["rank"] == (1 if full < gru else 2)
        assert s["ranks"]["mpjpe"]["gap_to_best_other"] == pytest.approx(full - gru)
    # Per model size at the most data, the first variant's standing in words: best on all
    # three metrics, or which variant beats it on which.
    lines = text.splitlines()
    for model in ("micro", "tiny"):
        said = lines[lines.index(f"At the most data, model {model}:") + 1]
        means = {v: {k: np.mean([m[k] for m in per[(model, 1.0, v)]]) for k in ("mpjpe", "pa_mpjpe", "accel")}
                 for v in ("full", "gru only")}
        lost = [k for k in ("mpjpe", "pa_mpjpe", "accel") if means["gru only"][k] < means["full"][k]]
        assert ("the paper's ordering (Tables 2-3) holds here" in said) == (not lost), model
        for k, head in (("mpjpe", "MPJPE"), ("pa_mpjpe", "PA-MPJPE"), ("accel", "Accel")):
            named = f"{head} (gru only: {means['gru only'][k]:.1f} against {means['full'][k]:.1f})"
            assert (named in said) == (k in lost), (model, k)
    assert (tmp / "grid/report/ablation_scaling.png").stat().st_size > 10000
