"""`lidarcap run`: simulate → pretrain → fine-tune (when a target domain is set) → evaluate,
then a report folder with the paper-style tables and figures.

Every stage's config is loaded and checked before the first stage runs. Every stage is
cached by a content hash of its config and inputs (lidarcap.runner), so a rerun skips
finished stages and an interrupted one resumes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from dataclasses import field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from common.atomic import write_text
from common.config import ConfigError, load_config, rng, to_dict
from lidarcap.runner import (Dataset, Runner, baseline_evaluation, mean_pose, points_and_distance,
                             simulate_config, train_config, write_json)

if TYPE_CHECKING:
    from simulate.config import SimulateConfig
    from simulate.executors import RayExecutor
    from train.config import TrainConfig


@dataclasses.dataclass
class DomainConfig:
    """A data domain: simulated from a simulate config, or existing split files."""

    simulate: Path | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    train: list[Path] = field(default_factory=list)
    test: list[Path] = field(default_factory=list)

    def validate(self) -> None:
        if (self.simulate is None) == (not (self.train or self.test)):
            raise ConfigError("expected either 'simulate' (a simulate config) or 'train'/'test' split files")
        if self.simulate is None and self.overrides:
            raise ConfigError("key 'overrides' applies to 'simulate' only")


@dataclasses.dataclass
class FinetuneConfig:
    config: Path | None = None          # default: the pretraining config
    # Dotted train-config keys on top of pretrain_overrides, for fine-tuning and scratch.
    overrides: dict[str, Any] = field(default_factory=dict)
    fraction: float = field(default=0.1, metadata=rng(0.0, 1.0, lo_open=True))
    freeze_encoder: bool = False
    scratch: bool = True                # also train from scratch on the same labels
    # On top of `overrides` for the scratch run only: a fine-tuning learning rate is
    # usually too small to train a network from its random start.
    scratch_overrides: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        if self.scratch_overrides and not self.scratch:
            raise ConfigError("key 'scratch_overrides' applies to the scratch run, and 'scratch' is false")


@dataclasses.dataclass
class PipelineConfig:
    name: str = "pipeline"
    out: Path = Path("runs/pipeline")
    source: DomainConfig = field(default_factory=lambda: DomainConfig(simulate=Path("configs/simulate/quick.yaml")))
    target: DomainConfig | None = None
    pretrain: Path = Path("configs/train/tiny.yaml")
    pretrain_overrides: dict[str, Any] = field(default_factory=dict)
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    examples: int = field(default=4, metadata=rng(0, 16))
    distance_edges: list[float] = field(default_factory=lambda: [11.0, 14.0, 17.0, 20.0, 23.0, 26.0, 29.0])
    # Printed beside the results: what these numbers do not show (e.g. that a model this
    # small does not rank the paper's ablations as the paper does).
    note: str = ""
    progress: bool = True
    # Simulation processes, one per core at most; the data are the same for any count.
    workers: int = field(default=1, metadata=rng(1, 256))

    def validate(self) -> None:
        if self.target is None:
            default = FinetuneConfig()
            given = [f"finetune.{f.name}" for f in dataclasses.fields(FinetuneConfig)
                     if getattr(self.finetune, f.name) != getattr(default, f.name)]
            if given:
                raise ConfigError(f"key(s) {', '.join(given)} apply to fine-tuning on a target domain, "
                                  f"and there is no 'target'")
        check_workers(self.workers, self.source, self.target)


def check_workers(workers: int, *domains: DomainConfig | None) -> None:
    """Refuse simulation processes where no domain is simulated: they would do nothing."""
    if workers > 1 and not any(d is not None and d.simulate is not None for d in domains):
        raise ConfigError(f"key 'workers': {workers} simulation processes, and no domain is simulated "
                          f"here (all are split files)")


def load_pipeline_config(path: str | Path, overrides: dict[str, Any] | None = None) -> PipelineConfig:
    return load_config(PipelineConfig, path, overrides)


def load_domain(where: str, d: DomainConfig) -> SimulateConfig | None:
    """The simulate config of domain `d` (key `where`) with its overrides; None for split files."""
    return None if d.simulate is None else simulate_config(where, d.simulate, d.overrides)


def domain_data(runner: Runner, name: str, d: DomainConfig, simulate: SimulateConfig | None) -> Dataset:
    """The data of domain `d`: simulated from `simulate` (from `load_domain`), or its split files."""
    if simulate is not None:
        return runner.simulate(name, simulate)
    return runner.real(name, d.train, d.test)


@dataclasses.dataclass(frozen=True)
class StageConfigs:
    """Every stage config of a pipeline, with its overrides, loaded before any stage runs."""

    source: SimulateConfig | None
    target: SimulateConfig | None
    pretrain: TrainConfig
    finetune: TrainConfig | None
    scratch: TrainConfig | None


def stage_configs(cfg: PipelineConfig) -> StageConfigs:
    """Load and check every stage config `cfg` names; an error names the key that gave it."""
    has_target = cfg.target is not None
    ft_path = cfg.finetune.config or cfg.pretrain
    ft_over = {**cfg.pretrain_overrides, **cfg.finetune.overrides}
    return StageConfigs(
        source=load_domain("source", cfg.source),
        target=load_domain("target", cfg.target) if has_target else None,
        pretrain=train_config("pretrain", cfg.pretrain, cfg.pretrain_overrides),
        finetune=train_config("finetune", ft_path, ft_over) if has_target else None,
        scratch=train_config("finetune.scratch_overrides", ft_path, {**ft_over, **cfg.finetune.scratch_overrides})
        if has_target and cfg.finetune.scratch else None)


def run_pipeline(cfg: PipelineConfig, executor: RayExecutor | None = None) -> Path:
    """Run every stage (cached) and write `<out>/report/report.md`; returns its path.

    With `executor` the simulations and the stages that do not wait on each other (the
    fine-tuning and scratch runs, the evaluations) run as Ray tasks.
    """
    with executor.session() if executor is not None else contextlib.nullcontext():
        return _run_pipeline(cfg, executor)


def _run_pipeline(cfg: PipelineConfig, executor: RayExecutor | None) -> Path:
    t0 = time.perf_counter()
    stages = stage_configs(cfg)
    runner = Runner(cfg.out, progress=cfg.progress, workers=cfg.workers, executor=executor)
    source = domain_data(runner, "source", cfg.source, stages.source)
    (pre,) = runner.each([partial(runner.train, "pretrain", stages.pretrain, source)])
    runs = [pre]
    evals = [partial(runner.evaluate, "pretrain-on-source", pre, source)]
    target = None
    if cfg.target is not None:
        target = domain_data(runner, "target", cfg.target, stages.target)
        trains = [partial(runner.train, "finetune", stages.finetune, target, init=pre,
                          freeze=cfg.finetune.freeze_encoder, fraction=cfg.finetune.fraction)]
        if stages.scratch is not None:
            trains.append(partial(runner.train, "scratch", stages.scratch, target, fraction=cfg.finetune.fraction))
        runs += runner.each(trains)
        evals.append(partial(runner.evaluate, "pretrain-on-target", pre, target))
        evals += [partial(runner.evaluate, f"{r['name']}-on-target", r, target) for r in runs[1:]]
    evals = runner.each(evals)
    # Context for the numbers: the mean training pose, scored like a model.
    from motions.body import load_body_model

    data_cfg = stages.pretrain.data
    body = load_body_model(stages.pretrain.body)
    still = mean_pose(source.train, data_cfg)
    baselines = [baseline_evaluation("mean-pose-on-source", still, source, body, data_cfg)]
    if target is not None:
        baselines.append(baseline_evaluation("mean-pose-on-target", still, target, body, data_cfg))
    return write_report(cfg, runner, source, target, runs, evals, baselines, body, data_cfg,
                        time.perf_counter() - t0)


# ------------------------------------------------------------------------- report

_ROW_LABELS = {
    "pretrain-on-source": "Pretrained on source, tested on source",
    "pretrain-on-target": "Pretrained on source, tested on target (zero-shot)",
    "finetune-on-target": "Pretrain + fine-tune, tested on target",
    "scratch-on-target": "Scratch on target labels, tested on target",
    "mean-pose-on-source": "Mean training pose (baseline), tested on source",
    "mean-pose-on-target": "Mean training pose (baseline), tested on target",
}


def _example_frames(ev: dict, data: Dataset, n: int, body) -> list[dict]:
    """Frames spread over distance with points, GT and predicted meshes in the sensor frame."""
    import h5py

    from common.layout import frame_points

    pred = np.load(ev["predictions"])
    keys = ("pose", "shape", "trans", "point_clouds", "points_num")
    with h5py.File(data.test[0], "r") as h5:
        arrays = {k: h5[k][()] for k in keys}
        dist = h5["distance"][()] if "distance" in h5 else np.full(len(arrays["pose"]), np.nan)
    m = min(len(arrays["pose"]), len(pred["gt_pose"]))
    # Predictions follow the file's frame order; check that before trusting the pairing.
    if not np.allclose(pred["gt_pose"][:m], arrays["pose"][:m], atol=1e-5):
        return []
    valid = pred["valid"][:m].astype(bool) & np.isfinite(dist[:m])
    idx = np.flatnonzero(valid)
    if not len(idx) or n == 0:
        return []
    chosen = idx[np.argsort(dist[idx])][np.linspace(0, len(idx) - 1, min(n, len(idx))).round().astype(int)]
    out = []
    for i in chosen:
        gt = body.forward(arrays["pose"][i], arrays["shape"][i], arrays["trans"][i])
        pr = body.forward(pred["pred_pose"][i], arrays["shape"][i], arrays["trans"][i])
        points = frame_points(arrays["point_clouds"][i], arrays["points_num"][i])
        err = np.linalg.norm((pr.joints[0] - pr.joints[0, :1]) - (gt.joints[0] - gt.joints[0, :1]), axis=1).mean()
        # Turned about the sensor's vertical so the person lies along +x: the report's
        # "front" view then looks from the sensor, whatever the person's bearing. The bearing
        # is the pelvis's: trans sits J0 (23 cm along the model's y) away from it.
        b = np.arctan2(gt.joints[0, 0, 1], gt.joints[0, 0, 0])
        turn = np.array([[np.cos(b), np.sin(b), 0.0], [-np.sin(b), np.cos(b), 0.0], [0.0, 0.0, 1.0]]).T
        points, gt_v, pr_v = (a @ turn for a in (points, gt.vertices[0], pr.vertices[0]))
        out.append(dict(points=points, gt_vertices=gt_v, pred_vertices=pr_v,
                        distance=float(dist[i]), n_points=int(arrays["points_num"][i]), mpjpe=1000 * err))
    return out


def _input_note(data) -> str:
    """What the network saw, from the pretraining run's data config."""
    what = "GT trans" if data.normalize == "trans" else "the centroid of the frame's distinct points"
    note = f"Input = points − {what}"
    if data.view == "bearing":
        note += (", each window turned by minus the person's bearing from the sensor (`view: bearing`; "
                 "outputs turned back); the mean-pose rows answer one pose in that same view")
    return note + "."


def write_report(cfg: PipelineConfig, runner: Runner, source: Dataset, target: Dataset | None,
                 runs: list[dict], evals: list[dict], baselines: list[dict], body, data_cfg,
                 seconds: float) -> Path:
    """`data_cfg`: the pretraining run's data config (what the network saw)."""
    from lidarcap import report
    from train.evaluate import markdown_table

    folder = Path(cfg.out) / "report"
    folder.mkdir(parents=True, exist_ok=True)
    figures = {"training_curves.png": report.training_curves(runs, folder / "training_curves.png"),
               "mpjpe_vs_distance.png": report.metric_vs_distance(evals, folder / "mpjpe_vs_distance.png")}
    domains = {"source": points_and_distance(source.train + source.test)}
    if target is not None:
        domains["target"] = points_and_distance(target.train + target.test)
    figures["points_vs_distance.png"] = report.points_vs_distance(domains, folder / "points_vs_distance.png",
                                                                  cfg.distance_edges)
    shown = evals[-2] if target is not None and cfg.finetune.scratch else evals[-1]
    shown_data = target if target is not None else source
    frames = _example_frames(shown, shown_data, cfg.examples, body)
    if frames:
        figures["example_scans.png"] = report.example_scans(frames, body.faces, folder / "example_scans.png")

    rows = [(_ROW_LABELS.get(ev["name"], ev["name"]), ev["unpadded"]) for ev in evals + baselines]
    official_rows = [(_ROW_LABELS.get(ev["name"], ev["name"]), ev["official"]) for ev in evals]
    lines = [f"# lidarcap-synth report: {cfg.name}", "",
             f"Total time {seconds:.0f} s (cached stages count as 0).", "",
             "## Results (Table 1 layout; test frames without end padding)", "", markdown_table(rows),
             "The official protocol (lidarcap.md §5) counts the end-padding frames too:", "",
             markdown_table(official_rows),
             "Metrics: β = 0 body, root-aligned, 24 joints, mm; PCK thresholds 153.8 / 256.4 mm; "
             "Accel in mm/frame² over concatenated frames. " + _input_note(data_cfg), ""]
    lines += [f"**Note:** {cfg.note.strip()}", ""] if cfg.note.strip() else []
    if target is not None:
        lines += [f"Fine-tuning and scratch use {100 * cfg.finetune.fraction:g} % of the target's training "
                  f"sequences{' with a frozen encoder' if cfg.finetune.freeze_encoder else ''}.", ""]
    lines += ["## Data", ""]
    for name, (counts, dist) in domains.items():
        ok = np.isfinite(dist)
        lines.append(f"- {name}: {len(counts)} frames, points per frame median {np.median(counts):.0f} "
                     f"(range {counts.min()}–{counts.max()}), distance "
                     f"{np.nanmin(dist) if ok.any() else float('nan'):.1f}–"
                     f"{np.nanmax(dist) if ok.any() else float('nan'):.1f} m")
    lines += ["", "## Figures", ""]
    lines += [f"![{k}]({k})" for k in figures]
    lines += ["", "## Timings (s)", "", "| stage | seconds |", "|---|---:|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in runner.timings.items()]
    lines += ["", "## Settings", "", "```yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).rstrip(), "```", ""]
    path = folder / "report.md"
    write_text(path, "\n".join(lines))
    write_json(folder / "results.json", {"evaluations": evals, "baselines": baselines, "timings": runner.timings,
                                         "runs": [{k: r[k] for k in ("name", "key", "checkpoint", "best", "epochs")}
                                                  for r in runs]})
    return path
