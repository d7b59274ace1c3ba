"""`lidarcap study ...`: the paper-style studies, each a composition of cached stages.

- sensors: train on sensor A, test on sensor B over a list of presets (MPJPE matrix, heatmap),
  plus models trained on sensor mixtures: leave-one-out ("mixture": the column's sensor is
  never seen in training) and all sensors ("mixture, all"); docs/studies.md;
- distance: points and error against distance (the paper's distance figure);
- fraction: scratch against pretrain + fine-tune at several label fractions (a curve);
- ablation: model/loss variants by config overrides (the paper's Tables 2–3), optionally
  over model sizes, shares of the training data and seeds (a scaling study).

Each study loads and checks every stage config it names before its first stage runs.
Its trainings and evaluations that do not depend on each other go to `Runner.each`, so
with a Ray executor they run as one task per cell; the report is the same either way.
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

from common.atomic import write_text
from common.config import ConfigError, load_config, rng
from lidarcap.pipeline import DomainConfig, check_workers, domain_data, load_domain
from lidarcap.runner import Runner, points_and_distance, simulate_config, train_config, write_json

if TYPE_CHECKING:
    from simulate.executors import RayExecutor


@dataclasses.dataclass
class SensorStudyConfig:
    name: str = "sensors"
    out: Path = Path("runs/study-sensors")
    simulate: Path = Path("configs/simulate/quick.yaml")   # everything but the sensor
    sensors: list[str] = field(default_factory=lambda: ["ouster-os1-128", "velodyne-hdl-64e"])
    train: Path = Path("configs/train/tiny.yaml")
    train_overrides: dict[str, Any] = field(default_factory=dict)
    # The two mixture rows: leave-one-out per column, and all sensors.
    mixture: bool = True
    # Per-sequence randomization of the mixture datasets (simulate.sensor_mix ranges).
    mixture_ranges: dict[str, Any] = field(default_factory=dict)
    # On top of train_overrides, for the mixture rows' trainings only.
    mixture_train_overrides: dict[str, Any] = field(default_factory=dict)
    # The mixture rows' trainings also thin a share of their windows to the grid of one of
    # their own sensors (train.beam_emulation; never the held-out one).
    mixture_beam_emulation: float = field(default=0.0, metadata=rng(0.0, 1.0))
    progress: bool = True
    workers: int = field(default=1, metadata=rng(1, 256))   # simulation processes

    def validate(self) -> None:
        if len(self.sensors) < 2 or len(set(self.sensors)) != len(self.sensors):
            raise ConfigError("key 'sensors': expected at least two distinct sensor presets or files")
        if not self.mixture and (self.mixture_ranges or self.mixture_train_overrides or self.mixture_beam_emulation):
            raise ConfigError("keys 'mixture_*': set with mixture: false, where no mixture row is trained")


@dataclasses.dataclass
class DistanceStudyConfig:
    name: str = "distance"
    out: Path = Path("runs/study-distance")
    data: DomainConfig = field(default_factory=lambda: DomainConfig(simulate=Path("configs/simulate/quick.yaml")))
    train: Path = Path("configs/train/tiny.yaml")
    train_overrides: dict[str, Any] = field(default_factory=dict)
    progress: bool = True
    workers: int = field(default=1, metadata=rng(1, 256))   # simulation processes

    def validate(self) -> None:
        check_workers(self.workers, self.data)


@dataclasses.dataclass
class FractionStudyConfig:
    name: str = "fraction"
    out: Path = Path("runs/study-fraction")
    source: DomainConfig = field(default_factory=lambda: DomainConfig(simulate=Path("configs/simulate/quick.yaml")))
    target: DomainConfig = field(default_factory=lambda: DomainConfig(simulate=Path("configs/simulate/quick.yaml")))
    train: Path = Path("configs/train/tiny.yaml")
    train_overrides: dict[str, Any] = field(default_factory=dict)
    fractions: list[float] = field(default_factory=lambda: [0.01, 0.1, 1.0], metadata=rng(0.0, 1.0, lo_open=True))
    # On top of train_overrides for the fine-tuning runs only (e.g. a smaller lr).
    finetune_overrides: dict[str, Any] = field(default_factory=dict)
    freeze_encoder: bool = False
    progress: bool = True
    workers: int = field(default=1, metadata=rng(1, 256))   # simulation processes

    def validate(self) -> None:
        check_workers(self.workers, self.source, self.target)


@dataclasses.dataclass
class AblationStudyConfig:
    name: str = "ablation"
    out: Path = Path("runs/study-ablation")
    data: DomainConfig = field(default_factory=lambda: DomainConfig(simulate=Path("configs/simulate/quick.yaml")))
    # One training config, or model sizes: label -> training config (a scaling study).
    train: Path | dict[str, Path] = Path("configs/train/tiny.yaml")
    # Dotted train-config overrides of every variant, under the variant's own.
    train_overrides: dict[str, Any] = field(default_factory=dict)
    # Row label -> dotted train-config overrides (e.g. {model.temporal: gru_only}). The first
    # is the reference whose rank the report states (the paper's full model).
    variants: dict[str, dict[str, Any]] = field(default_factory=lambda: {"P++ / ST-GCN (full)": {}})
    # The data-size axis: shares of the training sequences (data.fraction_unit) per cell.
    fractions: list[float] = field(default_factory=lambda: [1.0], metadata=rng(0.0, 1.0, lo_open=True))
    # Training seeds of every cell (each replaces the config's `seed`, which also draws a
    # fraction's sequences); empty: the config's own seed, one run per cell.
    seeds: list[int] = field(default_factory=list, metadata=rng(0))
    progress: bool = True
    workers: int = field(default=1, metadata=rng(1, 256))   # simulation processes

    def validate(self) -> None:
        if not self.variants:
            raise ConfigError("key 'variants': expected at least one variant")
        if isinstance(self.train, dict) and not self.train:
            raise ConfigError("key 'train': expected a training config or at least one model size")
        for key, values in (("fractions", self.fractions), ("seeds", self.seeds)):
            if len(set(values)) != len(values):
                raise ConfigError(f"key '{key}': expected distinct values, got {values}")
        if not self.fractions:
            raise ConfigError("key 'fractions': expected at least one share of the training data")
        check_workers(self.workers, self.data)

    def models(self) -> dict[str, Path]:
        """Model-size label -> training config ('' for a single config)."""
        return dict(self.train) if isinstance(self.train, dict) else {"": self.train}


STUDIES = {"sensors": SensorStudyConfig, "distance": DistanceStudyConfig,
           "fraction": FractionStudyConfig, "ablation": AblationStudyConfig}


def _write_report(folder: Path, title: str, body: list[str]) -> Path:
    """A study's report.md: a title, then the body lines."""
    path = folder / "report.md"
    write_text(path, "\n".join([f"# {title}", ""] + body + [""]))
    return path


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text).strip("-").lower() or "x"


def beam_grid(sensor: str) -> dict[str, Any]:
    """A sensor preset's angular grid as a train.beam_emulation target."""
    from simulate.sensors import load_sensor

    s = load_sensor(sensor)
    if s.kind != "spinning":
        raise ConfigError(f"{sensor}: beam emulation needs a spinning sensor's beams and columns")
    return {"name": sensor, "elevation_deg": list(s.beams.elevation_deg), "columns": int(s.columns)}


MIXTURE, MIXTURE_ALL = "mixture", "mixture, all"
# The goal for the leave-one-out mixture row: within 15 % of the diagonal.
GOAL = 1.15


def _mean_pose_mpjpe(name: str, data, train) -> float:
    """MPJPE (mm, unpadded test frames) of a model that answers the mean pose of `data`'s
    training windows whatever the points: the floor every trained model must beat."""
    from lidarcap.runner import baseline_evaluation, mean_pose
    from motions.body import load_body_model

    rotmats = mean_pose(data.train, train.data)
    return float(baseline_evaluation(name, rotmats, data, load_body_model(train.body), train.data)["unpadded"]["mpjpe"])


def run_sensors(cfg: SensorStudyConfig, executor: RayExecutor | None = None) -> Path:
    from lidarcap import report

    started = time.perf_counter()
    names = cfg.sensors
    sims = {s: simulate_config(f"simulate (sensor {s})", cfg.simulate, {"sensor": s}) for s in names}
    train = train_config("train", cfg.train, cfg.train_overrides)
    # The mixture rows' datasets and trainings: held-out column b -> (sensors, simulate, train).
    mixes: dict[str | None, tuple[list[str], Any, Any]] = {}
    for held in (list(names) + [None]) if cfg.mixture else []:
        used = [s for s in names if s != held]
        what = f"mixture without {held}" if held else "mixture of all"
        over = dict(cfg.mixture_train_overrides)
        if cfg.mixture_beam_emulation:
            over["data.beam_emulation"] = {"enabled": True, "probability": cfg.mixture_beam_emulation,
                                           "targets": [beam_grid(s) for s in used]}
        mixes[held] = (used, simulate_config(f"simulate ({what})", cfg.simulate,
                                             {"sensor": {"mixture": used, "ranges": cfg.mixture_ranges}}),
                       train_config(f"mixture_train_overrides ({what})", cfg.train, {**cfg.train_overrides, **over}))
    runner = Runner(cfg.out, cfg.progress, workers=cfg.workers, executor=executor)
    data = {s: runner.simulate(f"sensor-{_slug(s)}", sims[s]) for s in names}
    mix_data = {h: runner.simulate(f"mixture-{'without-' + _slug(h) if h else 'all'}", sim)
                for h, (_, sim, _) in mixes.items()}
    models = runner.each([partial(runner.train, f"on-{_slug(a)}", train, data[a]) for a in names]
                         + [partial(runner.train, f"mixture-{'without-' + _slug(h) if h else 'all'}", t, mix_data[h])
                            for h, (_, _, t) in mixes.items()])
    single, mixed = models[:len(names)], dict(zip(mixes, models[len(names):]))
    cells = [(a, b, model) for a, model in zip(names, single) for b in names]
    cells += [(MIXTURE, h, mixed[h]) for h in names if h in mixed]
    cells += [(MIXTURE_ALL, b, mixed[None]) for b in names if None in mixed]
    tag = {MIXTURE: "mixture", MIXTURE_ALL: "mixture-all"}
    evals = runner.each([partial(runner.evaluate, f"{tag.get(a) or _slug(a)}-on-{_slug(b)}", model, data[b])
                         for a, b, model in cells])
    rows = list(names) + ([MIXTURE, MIXTURE_ALL] if mixes else [])
    matrix = np.full((len(rows), len(names)), np.nan)
    for (a, b, _), ev in zip(cells, evals):
        matrix[rows.index(a), names.index(b)] = ev["unpadded"]["mpjpe"]
    baseline = [_mean_pose_mpjpe(f"mean-pose-on-{_slug(b)}", data[b], train) for b in names]
    points = {b: points_and_distance(data[b].test)[0] for b in names}
    per_person = [float(np.mean(points[b])) for b in names]
    diagonal = np.diag(matrix[:len(names)])
    ratios = matrix / diagonal[None, :]

    folder = Path(cfg.out) / "report"
    report.heatmap(matrix, rows, names, folder / "sensor_matrix.png",
                   "MPJPE: train on row sensor, test on column sensor", separator=len(names) if mixes else None)
    report.ratio_bars(ratios, rows, names, folder / "sensor_ratios.png", goal=GOAL)
    label = {MIXTURE: "mixture without the test sensor", MIXTURE_ALL: "mixture of all sensors"}
    curves = {"trained on the test sensor": diagonal,
              **{f"trained on {label.get(r, r)}": matrix[i] for i, r in enumerate(rows)}}
    report.generalization(per_person, curves, names, {"mean-pose baseline": baseline},
                          folder / "sensor_generalization.png")
    head = "| train \\ test | " + " | ".join(names) + " |"
    sep = "|---|" + "---:|" * len(names)
    lines = [head, sep]
    lines += [f"| {a} | " + " | ".join(f"{v:.1f}" for v in row) + " |" for a, row in zip(rows, matrix)]
    lines += ["| mean-pose baseline | " + " | ".join(f"{v:.1f}" for v in baseline) + " |"]
    lines += ["", "MPJPE in mm (root-aligned, β = 0, unpadded test frames). Rows: trained on that sensor; "
              f"'{MIXTURE}': trained on a mixture of the other sensors (the column's sensor never seen); "
              f"'{MIXTURE_ALL}': trained on a mixture of all of them.", "", "![matrix](sensor_matrix.png)", "",
              "## Against the diagonal", "", "Each cell over the column's own-sensor model (1.00 = as good as "
              "training on the test sensor; the issue's goal for the mixture row: at most 1.15).", "", head, sep]
    lines += [f"| {a} | " + " | ".join(f"{v:.2f}" for v in row) + " |" for a, row in zip(rows, ratios)]
    lines += ["", "![ratios](sensor_ratios.png)", "", "## Points per person", "",
              "| test sensor | frames | mean points | median points |", "|---|---:|---:|---:|"]
    lines += [f"| {b} | {len(points[b])} | {np.mean(points[b]):.1f} | {np.median(points[b]):.0f} |" for b in names]
    lines += ["", "Raw crop points per test frame (before the 512-point rule).", "",
              "![generalization](sensor_generalization.png)", "",
              f"Stages {sum(runner.timings.values()):.0f} s (cached ones count the time they took when run); "
              f"this run {time.perf_counter() - started:.0f} s."]
    write_json(folder / "sensor_matrix.json", {"sensors": names, "rows": rows, "mpjpe": matrix.tolist(),
                                                "ratio_to_diagonal": ratios.tolist(), "mean_pose_mpjpe": baseline,
                                                "points_per_person": dict(zip(names, per_person)),
                                                "mixtures": {h or "all": used for h, (used, _, _) in mixes.items()},
                                                "stage_seconds": runner.timings,
                                                "wall_seconds": time.perf_counter() - started})
    return _write_report(folder, f"Sensor-pattern generalization: {cfg.name}", lines)


def run_distance(cfg: DistanceStudyConfig, executor: RayExecutor | None = None) -> Path:
    from lidarcap import report

    sim = load_domain("data", cfg.data)
    train = train_config("train", cfg.train, cfg.train_overrides)
    runner = Runner(cfg.out, cfg.progress, workers=cfg.workers, executor=executor)
    data = domain_data(runner, "data", cfg.data, sim)
    (model,) = runner.each([partial(runner.train, "model", train, data)])
    (ev,) = runner.each([partial(runner.evaluate, "model-on-test", model, data)])
    counts, dist = points_and_distance(data.test)
    baseline = _mean_pose_mpjpe("mean-pose", data, train)
    folder = Path(cfg.out) / "report"
    fig, ax = report.plt.subplots(figsize=(7, 4))
    ax2 = ax.twinx()
    mids, med, err = [], [], []
    rows = ["| distance (m) | frames | median points | MPJPE (mm) | PA-MPJPE (mm) |", "|---|---:|---:|---:|---:|"]
    # The evaluation's own bins (the paper's 3 m bins, open at both ends).
    for b in ev["unpadded"].get("bins", []):
        hi = np.inf if b["hi"] is None else b["hi"]
        sel = (dist >= b["lo"]) & (dist < hi)
        if not sel.any() or not b["n_frames"]:
            continue
        mids.append(float(np.median(dist[sel])))
        med.append(float(np.median(counts[sel])))
        err.append(b["mpjpe"])
        rows.append(f"| {b['label']} | {int(sel.sum())} | {med[-1]:.0f} | {b['mpjpe']:.1f} | {b['pa_mpjpe']:.1f} |")
    ax.bar(mids, med, width=1.5, alpha=0.4, color="tab:blue", label="median points")
    ax2.plot(mids, err, "o-", color="tab:red", label="MPJPE")
    report.reference_lines(ax2, {f"all frames ({ev['unpadded']['mpjpe']:.0f} mm)": ev["unpadded"]["mpjpe"],
                                 f"mean-pose baseline ({baseline:.0f} mm)": baseline})
    ax2.legend(fontsize=7, loc="upper left")
    ax.set_xlabel("distance to the sensor (m)")
    ax.set_ylabel("points on the person", color="tab:blue")
    ax2.set_ylabel("MPJPE (mm)", color="tab:red")
    ax.set_title("points and error against distance")
    report.save(fig, folder / "distance.png")
    rows += ["", f"All test frames: {ev['unpadded']['mpjpe']:.1f} mm; the mean-pose baseline (the training "
             f"poses' mean, whatever the points): {baseline:.1f} mm."]
    return _write_report(folder, f"Distance analysis: {cfg.name}", rows + ["", "![distance](distance.png)"])


def run_fraction(cfg: FractionStudyConfig, executor: RayExecutor | None = None) -> Path:
    from lidarcap import report

    source_sim = load_domain("source", cfg.source)
    target_sim = load_domain("target", cfg.target)
    # Pretraining and scratch runs train the same config.
    train = train_config("train", cfg.train, cfg.train_overrides)
    finetune = train_config("finetune_overrides", cfg.train, {**cfg.train_overrides, **cfg.finetune_overrides})
    runner = Runner(cfg.out, cfg.progress, workers=cfg.workers, executor=executor)
    source = domain_data(runner, "source", cfg.source, source_sim)
    target = domain_data(runner, "target", cfg.target, target_sim)
    (pre,) = runner.each([partial(runner.train, "pretrain", train, source)])
    # Per fraction: the fine-tuned model, then the one from scratch.
    models = runner.each([stage for f in cfg.fractions for stage in (
        partial(runner.train, f"finetune-{f:g}", finetune, target, init=pre, freeze=cfg.freeze_encoder, fraction=f),
        partial(runner.train, f"scratch-{f:g}", train, target, fraction=f))])
    # The last evaluation: the pretrained model on the target as it is (zero-shot).
    evals = runner.each([partial(runner.evaluate, m["name"], m, target) for m in models]
                        + [partial(runner.evaluate, "pretrain-on-target", pre, target)])
    zero_shot = evals.pop()["unpadded"]["mpjpe"]
    baseline = _mean_pose_mpjpe("mean-pose-on-target", target, train)
    mpjpe = [ev["unpadded"]["mpjpe"] for ev in evals]
    results = {"scratch": mpjpe[1::2], "pretrain + finetune": mpjpe[0::2]}
    folder = Path(cfg.out) / "report"
    fig, ax = report.plt.subplots(figsize=(6, 4))
    for name, vals in results.items():
        ax.plot([100 * f for f in cfg.fractions], vals, "o-", label=name)
    report.reference_lines(ax, {f"zero-shot: pretrained only ({zero_shot:.0f} mm)": zero_shot,
                                f"mean-pose baseline ({baseline:.0f} mm)": baseline})
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(report.matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_xlabel("target labels used (%)")
    ax.set_ylabel("MPJPE on target test (mm)")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    ax.set_title("value of synthetic pretraining")
    report.save(fig, folder / "fraction.png")
    rows = ["| labels (%) | scratch MPJPE (mm) | pretrain + finetune MPJPE (mm) |", "|---:|---:|---:|"]
    rows += [f"| {100 * f:g} | {a:.1f} | {b:.1f} |" for f, a, b in
             zip(cfg.fractions, results["scratch"], results["pretrain + finetune"])]
    rows += ["", f"Zero-shot (pretrained on the source, no target labels): {zero_shot:.1f} mm; the mean-pose "
             f"baseline (the target training poses' mean, whatever the points): {baseline:.1f} mm."]
    write_json(folder / "fraction.json", {"fractions": cfg.fractions, **results, "zero_shot": zero_shot,
                                          "mean_pose": baseline})
    return _write_report(folder, f"Label fraction: {cfg.name}", rows + ["", "![fraction](fraction.png)"])


ABLATION_METRICS = (("mpjpe", "MPJPE (mm)"), ("pa_mpjpe", "PA-MPJPE (mm)"), ("accel", "Accel (mm/f²)"))


def _ablation_cell_name(cfg: AblationStudyConfig, label: str, model: str, fraction: float,
                        seed: int | None) -> str:
    """A cell's stage name: the variant, plus each axis the study sweeps."""
    parts = [f"variant-{_slug(label)}"] + ([_slug(model)] if model else [])
    parts += [f"f{fraction:g}"] if cfg.fractions != [1.0] else []
    return "-".join(parts + ([f"s{seed}"] if seed is not None else []))


def _mean_sd(values: list[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for one value)."""
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def run_ablation(cfg: AblationStudyConfig, executor: RayExecutor | None = None) -> Path:
    """Variants x model sizes x data sizes x seeds. One cell (one model, all the data, one
    seed) gives the paper-style table; a grid adds mean +- sd over seeds, where the first
    variant's rank holds or flips, and MPJPE against training windows per variant."""
    from train.evaluate import markdown_table

    started = time.perf_counter()
    sim = load_domain("data", cfg.data)
    seeds: list[int | None] = list(cfg.seeds) or [None]
    cells = []   # (model, fraction, seed, label, train config)
    for model, path in cfg.models().items():
        where = f"train.{model}" if model else "train"
        for label, overrides in cfg.variants.items():
            for seed in seeds:
                over = {**cfg.train_overrides, **overrides, **({"seed": seed} if seed is not None else {})}
                train = train_config(f"{where}, variants.{label}", path, over)
                cells += [(model, f, seed, label, train) for f in cfg.fractions]
    runner = Runner(cfg.out, cfg.progress, workers=cfg.workers, executor=executor)
    data = domain_data(runner, "data", cfg.data, sim)
    models = runner.each([partial(runner.train, _ablation_cell_name(cfg, label, m, f, seed), train, data,
                                  fraction=f) for m, f, seed, label, train in cells])
    evals = runner.each([partial(runner.evaluate, t["name"], t, data) for t in models])
    folder = Path(cfg.out) / "report"
    if len(cells) == len(cfg.variants):
        rows = [(label, ev["unpadded"]) for (_, _, _, label, _), ev in zip(cells, evals)]
        write_json(folder / "ablation.json", {label: m for label, m in rows})
        return _write_report(folder, f"Ablations: {cfg.name}", [markdown_table(rows), *_rank_lines(
            cfg, {label: [m] for label, m in rows}), *_grouping_lines(_first_variants(cells), data)])
    return _ablation_grid_report(cfg, cells, models, evals, data, folder, runner, started)


def _first_variants(cells: list) -> dict[str, Any]:
    """Model size -> the training config of its first PointNet++ cell (the grouping it uses)."""
    out: dict[str, Any] = {}
    for model, _, _, _, train in cells:
        if train.model.encoder == "pointnet2":
            out.setdefault(model, train)
    return out


def _variant_means(metrics: dict[str, list[dict]], key: str) -> dict[str, float]:
    """Variant label -> the mean of `key` over its seeds' metrics."""
    return {label: float(np.mean([m[key] for m in ms])) for label, ms in metrics.items()}


def _rank_lines(cfg: AblationStudyConfig, metrics: dict[str, list[dict]]) -> list[str]:
    """Whether the first variant has the lowest mean of each metric, said plainly."""
    if len(metrics) < 2:
        return []
    first = next(iter(cfg.variants))
    lost = []
    for key, head in ABLATION_METRICS:
        means = _variant_means(metrics, key)
        best = min(means, key=means.get)
        if best != first:
            lost.append(f"{head.split(' (')[0]} ({best}: {means[best]:.1f} against {means[first]:.1f})")
    if not lost:
        return ["", f"'{first}' has the lowest MPJPE, PA-MPJPE and Accel of the variants: with the paper's "
                    f"full model first, the paper's ordering (Tables 2-3) holds here."]
    return ["", f"**'{first}' is not the best variant here** on " + "; ".join(lost) + ". With the paper's "
                "full model first, the paper's ordering does not hold here: these ablations at this model and "
                "data size are not the paper's (docs/studies.md, 'The ablation ordering')."]


def _grouping_lines(models: dict[str, Any], data) -> list[str]:
    """Per model size (its first variant's training config): how its PointNet++ levels group
    the test crops (train.pointnet2.grouping_statistics), as a table."""
    import torch

    from train.pointnet2 import grouping_statistics
    from train.windows import WindowDataset

    if not models:
        return []
    lines = ["", "## Encoder grouping on the test crops", "",
             "Per set-abstraction level, over the real test frames at the model's points per frame: distinct "
             "input points per cloud (the 512-point rule pads a short crop with copies), distinct centres, "
             "distinct points per ball-query group, and the shares of groups with one distinct point and of "
             "padded neighbour slots.", "",
             "| model | points | level | centres / neighbours / radius | distinct inputs | distinct centres | "
             "distinct per group | one-point groups | padded slots |", "|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    for model, train in models.items():
        ds = WindowDataset(list(data.test), train.data)
        clouds = torch.cat([it["points"][it["valid"]] for it in (ds[i] for i in range(len(ds)))])
        for k, st in enumerate(grouping_statistics(clouds, train.model.encoder_levels()), start=1):
            lines.append(f"| {model or '-'} | {train.data.num_points} | {k} | {st['npoint']} / {st['nsample']} / "
                         f"{st['radius']:g} m | {st['distinct_input_points']:.1f} | {st['distinct_centres']:.1f} | "
                         f"{st['distinct_per_group']:.1f} | {st['single_point_groups']:.1%} | "
                         f"{st['padded_slots']:.1%} |")
    return lines


def _ablation_grid_report(cfg, cells, models, evals, data, folder: Path, runner: Runner, started: float) -> Path:
    from lidarcap import report

    first = next(iter(cfg.variants))
    # (model, fraction) -> label -> per-seed metrics; training windows and seconds per cell.
    grid: dict[tuple[str, float], dict[str, list[dict]]] = {}
    windows: dict[tuple[str, float], int] = {}
    seconds: dict[str, float] = {}
    for (model, f, seed, label, _), trained, ev in zip(cells, models, evals):
        grid.setdefault((model, f), {}).setdefault(label, []).append(ev["unpadded"])
        windows[(model, f)] = int(trained["history"][0]["train_windows"])
        seconds[model] = seconds.get(model, 0.0) + float(trained.get("seconds", 0.0))
    model_names = list(cfg.models())
    baseline = _mean_pose_mpjpe("mean-pose", data, cells[0][4])
    lines = [f"Variants x model sizes x training data x seeds ({len(cfg.seeds) or 1} per cell): mean ± sample "
             f"sd over seeds, unpadded test frames; a seed also draws which training sequences a share "
             f"keeps. The mean-pose baseline: {baseline:.1f} mm MPJPE."]
    summary = []
    for model in model_names:
        lines += ["", f"## Model: {model or 'the training config'}", "",
                  "| windows | variant | " + " | ".join(h for _, h in ABLATION_METRICS) + " | MPJPE per seed |",
                  "|---:|---|" + "---:|" * (len(ABLATION_METRICS) + 1)]
        for f in cfg.fractions:
            cell = grid[(model, f)]
            for label, ms in cell.items():
                stats = [_mean_sd([m[k] for m in ms]) for k, _ in ABLATION_METRICS]
                lines.append(f"| {windows[(model, f)]} | {label} | " + " | ".join(
                    f"{mu:.1f} ± {sd:.1f}" for mu, sd in stats) + " | " + ", ".join(
                    f"{m['mpjpe']:.1f}" for m in ms) + " |")
            ranks = {}
            for key, _ in ABLATION_METRICS:
                means = _variant_means(cell, key)
                order = sorted(means, key=means.get)
                ranks[key] = {"rank": order.index(first) + 1, "best": order[0],
                              "gap_to_best_other": means[first] - min(v for k, v in means.items() if k != first)
                              if len(means) > 1 else 0.0}
            summary.append({"model": model, "fraction": f, "windows": windows[(model, f)], "ranks": ranks})
        lines += ["", f"Training time of this model's cells: {seconds[model] / 60:.1f} min (one core each)."]
    lines += ["", "## Where the ordering holds", "",
              f"Rank of '{first}' among the {len(cfg.variants)} variants (1 = best) by the seed mean, and its "
              f"gap to the best other variant (mm, negative = ahead).", "",
              "| model | windows | " + " | ".join(h for _, h in ABLATION_METRICS) + " |",
              "|---|---:|" + "---:|" * len(ABLATION_METRICS)]
    lines += [f"| {s['model'] or '-'} | {s['windows']} | " + " | ".join(
        f"{s['ranks'][k]['rank']} ({s['ranks'][k]['gap_to_best_other']:+.1f})" for k, _ in ABLATION_METRICS) + " |"
              for s in summary]
    largest = {m: grid[(m, max(cfg.fractions))] for m in model_names}
    for m in model_names:
        lines += ["", f"At the most data, model {m or '-'}:"] + _rank_lines(cfg, largest[m])[1:]
    _ablation_plot(cfg, model_names, grid, windows, baseline, folder / "ablation_scaling.png", report)
    lines += ["", "![scaling](ablation_scaling.png)", *_grouping_lines(_first_variants(cells), data), "",
              f"Stages {sum(runner.timings.values()) / 60:.1f} min (cached ones count the time they took "
              f"when run); this run {(time.perf_counter() - started) / 60:.1f} min."]
    write_json(folder / "ablation.json", {
        "variants": list(cfg.variants), "models": model_names, "fractions": cfg.fractions, "seeds": cfg.seeds,
        "mean_pose_mpjpe": baseline, "summary": summary, "train_seconds": seconds,
        "cells": [{"model": m, "fraction": f, "seed": seed, "variant": label, "windows": windows[(m, f)],
                   "metrics": ev["unpadded"]} for (m, f, seed, label, _), ev in zip(cells, evals)]})
    return _write_report(folder, f"Ablations at scale: {cfg.name}", lines)


def _ablation_plot(cfg, model_names, grid, windows, baseline: float, path: Path, report) -> None:
    """Each metric (rows) against training windows per variant, a column per model size."""
    fig, axes = report.plt.subplots(len(ABLATION_METRICS), len(model_names), squeeze=False, sharex=True,
                                    figsize=(4.6 * len(model_names), 3.0 * len(ABLATION_METRICS)))
    for j, model in enumerate(model_names):
        x = [windows[(model, f)] for f in cfg.fractions]
        for i, (key, head) in enumerate(ABLATION_METRICS):
            ax = axes[i, j]
            for label in cfg.variants:
                stats = [_mean_sd([m[key] for m in grid[(model, f)][label]]) for f in cfg.fractions]
                ax.errorbar(x, [mu for mu, _ in stats], yerr=[sd for _, sd in stats], marker="o", capsize=3,
                            label=label)
            if key == "mpjpe":
                report.reference_lines(ax, {f"mean-pose baseline ({baseline:.0f} mm)": baseline})
            ax.set_xscale("log")
            ax.set_xticks(x, [str(v) for v in x])
            ax.xaxis.set_minor_formatter(report.matplotlib.ticker.NullFormatter())
            ax.grid(alpha=0.3, which="both")
            ax.set_ylabel(head)
            if i == 0:
                ax.set_title(f"model: {model or '-'}")
            if i == len(ABLATION_METRICS) - 1:
                ax.set_xlabel("training windows (T = 16)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=8, bbox_to_anchor=(0.5, -0.02))
    fig.suptitle("ablation variants against training data (mean ± sd over seeds)")
    fig.tight_layout(rect=(0, 0.07, 1, 0.97))
    report.save(fig, path)


RUNNERS = {"sensors": run_sensors, "distance": run_distance, "fraction": run_fraction, "ablation": run_ablation}


def run_study(kind: str, path: str | Path, overrides: dict[str, Any] | None = None,
              executor: RayExecutor | None = None) -> Path:
    """Run a study from its config; with `executor` its simulations and cells are Ray tasks."""
    cfg = load_config(STUDIES[kind], path, overrides)
    with executor.session() if executor is not None else contextlib.nullcontext():
        return RUNNERS[kind](cfg, executor)
