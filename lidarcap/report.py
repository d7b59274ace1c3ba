"""Figures and tables of a run's report (PNG via matplotlib, markdown tables); every PNG
names the package version in its Software text chunk."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.figures import save_png  # noqa: E402


def save(fig, path: str | Path) -> Path:
    return save_png(fig, path, dpi=110, bbox_inches="tight")


def training_curves(runs: list[dict], path: str | Path) -> Path:
    """Loss and validation MPJPE per epoch for each training run."""
    with_val = any("val_mpjpe_mm" in r for run in runs for r in run["history"])
    fig, axes = plt.subplots(1, 2 if with_val else 1, figsize=(11 if with_val else 6, 4), squeeze=False)
    ax1, ax2 = axes[0, 0], (axes[0, 1] if with_val else None)
    for run in runs:
        h = run["history"]
        ep = [r["epoch"] for r in h]
        line, = ax1.plot(ep, [r["train_loss"] for r in h], label=f"{run['name']} train")
        if any("val_loss" in r for r in h):
            ax1.plot(ep, [r.get("val_loss", np.nan) for r in h], "--", color=line.get_color(),
                     label=f"{run['name']} val")
        if ax2 is not None and any("val_mpjpe_mm" in r for r in h):
            ax2.plot(ep, [r.get("val_mpjpe_mm", np.nan) for r in h], color=line.get_color(), label=run["name"])
    ax1.set_yscale("log")
    ax1.set_xlabel("epoch")
    ax1.set_ylabel("loss")
    ax1.legend(fontsize=7)
    if ax2 is not None:
        ax2.set_xlabel("epoch")
        ax2.set_ylabel("validation MPJPE (mm)")
        ax2.legend(fontsize=7)
    fig.suptitle("training curves")
    return save(fig, path)


def metric_vs_distance(evals: list[dict], path: str | Path, metric: str = "mpjpe") -> Path:
    """A metric per distance bin (unpadded frames) for each evaluated model."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for ev in evals:
        bins = [b for b in ev["unpadded"].get("bins", []) if b["n_frames"] > 0]
        if not bins:
            continue
        # Open end bins (below the first edge, above the last) sit half a 3 m bin beyond it.
        centres = [b["hi"] - 1.5 if b["lo"] <= 0 else b["lo"] + 1.5 if b["hi"] is None
                   else 0.5 * (b["lo"] + b["hi"]) for b in bins]
        ax.plot(centres, [b[metric] for b in bins], "o-", label=ev["name"])
    ax.set_xlabel("distance to the sensor (m)")
    ax.set_ylabel(f"{metric.upper().replace('_', '-')} (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{metric} against distance")
    return save(fig, path)


def points_vs_distance(domains: dict[str, tuple[np.ndarray, np.ndarray]], path: str | Path,
                       edges: list[float]) -> Path:
    """Points per person against distance: scatter and per-bin median for each domain."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (counts, dist) in domains.items():
        ok = np.isfinite(dist)
        sc = ax.scatter(dist[ok], counts[ok], s=4, alpha=0.3)
        mids, med = [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = ok & (dist >= lo) & (dist < hi)
            if sel.any():
                mids.append(0.5 * (lo + hi))
                med.append(np.median(counts[sel]))
        ax.plot(mids, med, "o-", color=sc.get_facecolor()[0][:3], label=f"{name} (median)")
    ax.set_xlabel("distance to the sensor (m)")
    ax.set_ylabel("points on the person")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("points per frame against distance")
    return save(fig, path)


def example_scans(frames: list[dict], faces: np.ndarray, path: str | Path) -> Path:
    """Scans with the ground-truth (grey) and predicted (orange) bodies, seen from the sensor."""
    from motions.render import SENSOR_VIEWS, draw_mesh, draw_points

    fig, axes = plt.subplots(2, len(frames), figsize=(3.0 * len(frames), 6.4), squeeze=False)
    for c, fr in enumerate(frames):
        for r, view in enumerate(("front", "side")):
            ax = axes[r, c]
            draw_mesh(ax, fr["gt_vertices"], faces, view, color=(0.7, 0.72, 0.78), views=SENSOR_VIEWS, alpha=0.55)
            draw_mesh(ax, fr["pred_vertices"], faces, view, color=(0.95, 0.6, 0.25), views=SENSOR_VIEWS, alpha=0.55)
            draw_points(ax, fr["points"], view, views=SENSOR_VIEWS, size=5, color="black")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(f"{fr['distance']:.1f} m, {fr['n_points']} pts\nMPJPE {fr['mpjpe']:.0f} mm", fontsize=9)
    fig.suptitle("scan points (black), ground truth (grey), prediction (orange)")
    return save(fig, path)


def heatmap(matrix: np.ndarray, rows: list[str], cols: list[str], path: str | Path, title: str,
            label: str = "MPJPE (mm)", separator: int | None = None) -> Path:
    """Cells with their values; `separator`: a line above that row (e.g. between the
    single-sensor rows and the mixture rows)."""
    fig, ax = plt.subplots(figsize=(1.3 * len(cols) + 3, 1.0 * len(rows) + 2))
    im = ax.imshow(matrix, cmap="viridis_r")
    ax.set_xticks(range(len(cols)), cols, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("test sensor")
    ax.set_ylabel("train sensor")
    for i in range(len(rows)):
        for j in range(len(cols)):
            # Dark text on the light (low-error) end of the colour map.
            light = np.mean(im.cmap(im.norm(matrix[i, j]))[:3]) > 0.5
            ax.text(j, i, f"{matrix[i, j]:.0f}", ha="center", va="center", color="black" if light else "white",
                    fontsize=9)
    if separator is not None:
        ax.axhline(separator - 0.5, color="white", linewidth=3)
    fig.colorbar(im, ax=ax, label=label)
    ax.set_title(title)
    return save(fig, path)


def reference_lines(ax, lines: dict[str, float], axis: str = "y") -> None:
    """Dashed lines at given values (a baseline, a goal) with their labels in the legend."""
    styles = ["--", ":", "-.", (0, (5, 2, 1, 2))]
    for k, (label, value) in enumerate(lines.items()):
        if value is None or not np.isfinite(value):
            continue
        draw = ax.axhline if axis == "y" else ax.axvline
        draw(value, color="0.35", linestyle=styles[k % len(styles)], linewidth=1.2, label=label)


def ratio_bars(ratios: np.ndarray, rows: list[str], cols: list[str], path: str | Path,
               goal: float | None = None) -> Path:
    """Grouped bars: per test sensor (column), each training row's MPJPE over the column's
    own-sensor model, with the 1.0 line and the goal line."""
    fig, ax = plt.subplots(figsize=(1.6 * len(cols) + 3, 4))
    width = 0.8 / len(rows)
    x = np.arange(len(cols))
    for i, row in enumerate(rows):
        ax.bar(x + (i - (len(rows) - 1) / 2) * width, ratios[i], width, label=row)
    reference_lines(ax, {"own sensor (1.00)": 1.0, **({f"goal ({goal:.2f})": goal} if goal else {})})
    ax.set_xticks(x, cols, rotation=20, ha="right")
    ax.set_xlabel("test sensor")
    ax.set_ylabel("MPJPE / own-sensor MPJPE")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("error against the diagonal, per test sensor")
    return save(fig, path)


def generalization(points_per_person: list[float], curves: dict[str, np.ndarray], cols: list[str],
                   references: dict[str, list[float]], path: str | Path) -> Path:
    """MPJPE against the test sensor's mean points per person, one curve per training
    recipe (the first, trained on the test sensor itself, drawn thicker), and reference
    curves (e.g. the mean-pose baseline) dashed in grey."""
    order = np.argsort(points_per_person)
    x = np.asarray(points_per_person)[order]
    fig, ax = plt.subplots(figsize=(8.5, 4.5))
    for k, (name, y) in enumerate(curves.items()):
        ax.plot(x, np.asarray(y)[order], "o-", label=name, linewidth=2.2 if k == 0 else 1.2)
    for k, (name, y) in enumerate(references.items()):
        ax.plot(x, np.asarray(y)[order], "s--", color=str(0.3 + 0.2 * k), label=name)
    # The sensors' names on an axis of their own above the frame, where no curve runs.
    top = ax.secondary_xaxis("top")
    top.set_xticks(x, labels=list(np.asarray(cols)[order]), rotation=25, fontsize=7, ha="left", color="0.3")
    ax.set_xlabel("test sensor: mean points per person")
    ax.set_ylabel("MPJPE on the test sensor (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("generalization across beam patterns")
    return save(fig, path)
