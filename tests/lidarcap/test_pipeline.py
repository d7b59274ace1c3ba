"""The main job on a micro version of the demo: stages run, cache, and report; studies; export."""

import functools
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from lidarcap.cli import main as cli_main
from lidarcap.pipeline import load_pipeline_config, run_pipeline
from tests.train.test_metrics import loop_summary

ROOT = Path(__file__).resolve().parents[2]


def _micro(tmp_path: Path, edit=None) -> Path:
    """Demo configs shrunk to seconds: 2+1 sequences of 16 frames, one training epoch;
    `edit(config)` changes the pipeline config before it is written."""
    sims = {}
    for name in ("demo_source", "demo_target"):
        cfg = yaml.safe_load((ROOT / "configs/simulate" / f"{name}.yaml").read_text())
        cfg.update(train={"sequences": 2, "frames": 16}, test={"sequences": 1, "frames": 16})
        cfg["output"]["summary_scans"] = 0
        sims[name] = tmp_path / f"{name}.yaml"
        sims[name].write_text(yaml.safe_dump(cfg))
    pipe = yaml.safe_load((ROOT / "configs/pipeline/demo.yaml").read_text())
    pipe.update(out=str(tmp_path / "run"), progress=False,
                source={"simulate": str(sims["demo_source"])}, target={"simulate": str(sims["demo_target"])},
                pretrain=str(ROOT / "configs/train/tiny.yaml"),
                pretrain_overrides={**pipe["pretrain_overrides"], "epochs": 1, "batch_size": 2}, examples=2)
    pipe["finetune"].update(fraction=0.5, overrides={"epochs": 1, "batch_size": 2, "optim.lr": 2e-4},
                            scratch_overrides={"optim.lr": 1e-3})
    if edit is not None:
        edit(pipe)
    path = tmp_path / "micro.yaml"
    path.write_text(yaml.safe_dump(pipe))
    return path


@pytest.fixture(scope="module")
def micro_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pipeline")
    cfg_path = _micro(tmp)
    report = run_pipeline(load_pipeline_config(cfg_path))
    return tmp, cfg_path, report


def test_report_has_tables_figures_and_stages(micro_run):
    tmp, _, report = micro_run
    text = report.read_text()
    for row in ("Pretrained on source, tested on source", "tested on target (zero-shot)",
                "Pretrain + fine-tune", "Scratch on target labels"):
        assert row in text
    assert "| Method | MPJPE (mm) | PA-MPJPE (mm) | PCK@0.5 | PCK@0.3 | Accel (mm/f²) | PVE (mm) |" in text
    # The demo's note, beside the numbers: after the tables, before the data section.
    note = yaml.safe_load((ROOT / "configs/pipeline/demo.yaml").read_text())["note"]
    assert "ablation ordering does not hold" in note
    assert text.index("| Scratch on target labels") < text.index(f"**Note:** {note.strip()}") < text.index("## Data")
    # tiny.yaml's input, as the report states it.
    assert "Input = points − GT trans, each window turned by minus the person's bearing" in text
    for fig in ("training_curves.png", "mpjpe_vs_distance.png", "points_vs_distance.png", "example_scans.png"):
        assert (report.parent / fig).stat().st_size > 5000, fig
    results = json.loads((report.parent / "results.json").read_text())
    names = [e["name"] for e in results["evaluations"]]
    assert names == ["pretrain-on-source", "pretrain-on-target", "finetune-on-target", "scratch-on-target"]
    for ev in results["evaluations"]:
        m = ev["unpadded"]
        assert 0 < m["pa_mpjpe"] <= m["mpjpe"] + 1e-9 and 0 <= m["pck_0.3"] <= m["pck_0.5"] <= 1
    stages = sorted(p.name.rsplit("-", 1)[0] for p in (tmp / "run" / "stages").iterdir())
    assert stages == ["eval-finetune-on-target", "eval-pretrain-on-source", "eval-pretrain-on-target",
                      "eval-scratch-on-target", "simulate-source", "simulate-target",
                      "train-finetune", "train-pretrain", "train-scratch"]


# The report's table columns and the decimals it prints them with.
TABLE = (("mpjpe", 2), ("pa_mpjpe", 2), ("pck_0.5", 3), ("pck_0.3", 3), ("accel", 2), ("pve", 2))


@functools.lru_cache(maxsize=4)
def _posed_predictions(predictions: str) -> tuple[np.ndarray, ...]:
    """Root-aligned joints and vertices (pred, GT) of the unpadded frames of a predictions.npz:
    float32 poses on the free body (tiny.yaml's) at β = 0 without translation, joints
    J_regressor @ vertices, as the official protocol poses them."""
    from motions.body import load_body_model

    with np.load(predictions) as z:
        keep = z["valid"].astype(bool)
        pred, gt = z["pred_pose"][keep], z["gt_pose"][keep]
    body = load_body_model("free")
    reg = np.asarray(body.data.J_regressor, dtype=np.float64)

    def posed(pose):
        v = body.forward(pose.astype(np.float32)).vertices.astype(np.float64)
        j = reg @ v
        return j - j[:, :1], v

    (pj, pv), (gj, gv) = posed(pred), posed(gt)
    return pj, gj, pv, gv


def saved_prediction_summary(predictions: str | Path, frames=None) -> dict:
    """The metrics of a predictions.npz by the plain loops of tests/train/test_metrics.py; `frames`
    picks among its unpadded frames."""
    return loop_summary(*_posed_predictions(str(predictions)), frames)


def table_row(text: str, label: str) -> dict:
    """The first markdown table row of `label`, as {metric: value}."""
    row = next(line for line in text.splitlines() if line.startswith(f"| {label} |"))
    cells = [c.strip() for c in row.strip().strip("|").split("|")[1:]]
    return {key: float(c) for (key, _), c in zip(TABLE, cells)}


def test_report_table_is_the_metric_of_the_saved_predictions(micro_run):
    """The fine-tuned model's row of the report, recomputed from its predictions.npz."""
    _, _, report = micro_run
    results = json.loads((report.parent / "results.json").read_text())
    ev = next(e for e in results["evaluations"] if e["name"] == "finetune-on-target")
    want = saved_prediction_summary(ev["predictions"])
    assert want["n_frames"] == ev["unpadded"]["n_frames"] > 2
    row = table_row(report.read_text(), "Pretrain + fine-tune, tested on target")
    for key, digits in TABLE:
        assert row[key] == pytest.approx(want[key], abs=0.5 * 10 ** -digits + 1e-9), key
        assert ev["unpadded"][key] == pytest.approx(want[key], rel=1e-6), key


def test_finetune_starts_from_pretrained_weights(micro_run):
    import torch

    tmp, _, _ = micro_run
    results = json.loads((tmp / "run/report/results.json").read_text())
    ckpt = {r["name"]: r["checkpoint"] for r in results["runs"]}
    ft = torch.load(ckpt["finetune"], weights_only=True)
    sc = torch.load(ckpt["scratch"], weights_only=True)
    assert ft["init_from"] == ckpt["pretrain"] and sc["init_from"] is None
    # Fine-tuning takes finetune.overrides; scratch adds scratch_overrides on top.
    lr = {k: yaml.safe_load(Path(ckpt[k]).with_name("config.yaml").read_text())["optim"]["lr"]
          for k in ("pretrain", "finetune", "scratch")}
    assert lr["finetune"] == 2e-4 and lr["scratch"] == 1e-3 and lr["pretrain"] not in (2e-4, 1e-3)
    ft_cfg = yaml.safe_load(Path(ckpt["finetune"]).with_name("config.yaml").read_text())
    sc_cfg = yaml.safe_load(Path(ckpt["scratch"]).with_name("config.yaml").read_text())
    assert ft_cfg["epochs"] == sc_cfg["epochs"] == 1
    # Same seed and data for both: any difference comes from the fine-tune's starting weights.
    assert any(not torch.equal(ft["model"][k], sc["model"][k]) for k in ft["model"])


def test_rerun_skips_finished_stages_and_a_change_reruns_downstream(micro_run, capsys):
    tmp, cfg_path, _ = micro_run
    before = {p.name: p.stat().st_mtime for p in (tmp / "run/stages").iterdir()}
    assert cli_main(["run", "--config", str(cfg_path)]) == 0
    out = capsys.readouterr().out
    assert out.count("cached") == 9 and "report:" in out
    assert cli_main(["run", "--config", str(cfg_path), "--set", "finetune.fraction=1.0"]) == 0
    out = capsys.readouterr().out
    after = {p.name for p in (tmp / "run/stages").iterdir()}
    new = sorted(n.rsplit("-", 1)[0] for n in after - set(before))
    # Only the target-side training and its evaluations depend on the label fraction.
    assert new == ["eval-finetune-on-target", "eval-scratch-on-target", "train-finetune", "train-scratch"]


def test_export_ply_and_bad_config(micro_run, tmp_path, capsys):
    tmp, _, _ = micro_run
    results = json.loads((tmp / "run/report/results.json").read_text())
    ev = next(e for e in results["evaluations"] if e["name"] == "finetune-on-target")
    data = next((tmp / "run/stages").glob("simulate-target-*")) / "data" / "lidarcap_test.hdf5"
    assert cli_main(["export", "--data", str(data), "--predictions", ev["predictions"], "--out",
                     str(tmp_path / "ply"), "--frames", "0:3"]) == 0
    from motions.body import load_body_model
    from common.layout import read_split

    body = load_body_model("free")
    arr = read_split(data)
    # Files are named by the release layout's rule: row 1 is 000002.
    mesh = trimesh.load(tmp_path / "ply" / "gt" / "000002.ply", process=False)
    ref = body.forward(arr["pose"][1], arr["shape"][1], arr["trans"][1]).vertices[0]
    np.testing.assert_allclose(mesh.vertices, ref, atol=1e-5)
    np.testing.assert_array_equal(mesh.faces, body.faces)
    pts = trimesh.load(tmp_path / "ply" / "scan" / "000002.ply")
    assert len(pts.vertices) == int(arr["points_num"][1])
    assert sorted(p.name for p in (tmp_path / "ply" / "pred").iterdir()) == ["000001.ply", "000002.ply", "000003.ply"]

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsource: {simulate: a.yaml, train: [b.hdf5]}\n")
    assert cli_main(["run", "--config", str(bad)]) == 2
    assert "expected either 'simulate'" in capsys.readouterr().err


def _refused(tmp_path: Path, edit, capsys) -> str:
    """The error of running the micro pipeline changed by `edit`, checked to come before any
    stage ran: no output folder, so nothing was simulated."""
    cfg = _micro(tmp_path, edit)
    assert cli_main(["run", "--config", str(cfg)]) == 2
    assert not (tmp_path / "run").exists()
    return capsys.readouterr().err


def _set(*keys_value):
    """An edit setting the nested key path `keys_value[:-1]` to `keys_value[-1]`."""
    *keys, value = keys_value

    def edit(pipe):
        node = pipe
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return edit


@pytest.mark.parametrize("edit, named", [
    # The last stage config loaded: checked before the first simulation all the same.
    (_set("finetune", "scratch_overrides", {"optim.lrr": 1e-3}), ["finetune.scratch_overrides", "optim.lrr"]),
    (_set("finetune", "overrides", {"epochs": 1, "optim.lrr": 1e-3}), ["finetune:", "optim.lrr"]),
    (_set("target", "overrides", {"scene.placment": {}}), ["target:", "scene.placment"]),
    (_set("finetune", "config", "missing.yaml"), ["finetune:", "missing.yaml: config file not found"]),
])
def test_every_stage_config_is_checked_before_any_stage_runs(tmp_path, capsys, edit, named):
    err = _refused(tmp_path, edit, capsys)
    for text in named:
        assert text in err


@pytest.mark.parametrize("edit, named", [
    # A pipeline stage has no validation split: best.pt is the lowest training loss.
    (_set("pretrain_overrides", {"epochs": 1, "best_on": "val_mpjpe"}), ["pretrain:", "'best_on'", "validation"]),
    # Its label fraction is finetune.fraction (and all labels for pretraining).
    (_set("finetune", "overrides", {"data.fraction": 0.5}), ["finetune:", "'data.fraction'", "finetune.fraction"]),
    (lambda p: p.pop("target"), ["finetune.overrides, finetune.fraction, finetune.scratch_overrides",
                                 "no 'target'"]),
    (_set("finetune", "scratch", False), ["'scratch_overrides'", "'scratch' is false"]),
    (lambda p: p.update(source={"train": ["a.hdf5"], "test": ["b.hdf5"]}, target=None, finetune={}, workers=2),
     ["'workers'", "no domain is simulated"]),
])
def test_a_setting_that_would_do_nothing_is_refused(tmp_path, capsys, edit, named):
    err = _refused(tmp_path, edit, capsys)
    for text in named:
        assert text in err


def test_stage_configs_carry_their_overrides(tmp_path):
    from lidarcap.pipeline import stage_configs

    def no_scratch(pipe):
        pipe["finetune"].update(scratch=False, scratch_overrides={})

    stages = stage_configs(load_pipeline_config(_micro(tmp_path)))
    assert [c.optim.lr for c in (stages.finetune, stages.scratch)] == [2e-4, 1e-3]
    assert stages.pretrain.optim.lr == 1.5e-3 and stages.pretrain.epochs == stages.scratch.epochs == 1
    assert stages.target.train.sequences == 2 and stages.source.sensor != stages.target.sensor
    assert stage_configs(load_pipeline_config(_micro(tmp_path, no_scratch))).scratch is None
    assert not (tmp_path / "run").exists()


def test_export_rerun_recording(micro_run, tmp_path):
    pytest.importorskip("rerun")
    tmp, _, _ = micro_run
    data = next((tmp / "run/stages").glob("simulate-target-*")) / "data" / "lidarcap_test.hdf5"
    assert cli_main(["export", "--data", str(data), "--out", str(tmp_path / "ply"), "--frames", "0:2",
                     "--rerun", str(tmp_path / "scan.rrd")]) == 0
    assert (tmp_path / "scan.rrd").stat().st_size > 10000
