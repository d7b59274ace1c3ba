"""What a generated dataset holds: frame counts, points per frame against distance, and pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from common.figures import save_png


def points_by_distance(counts: np.ndarray, distance: np.ndarray, edges: list[float]) -> list[dict]:
    """Points per frame in each distance bin [edges[i], edges[i+1]) (frames outside all bins are left out)."""
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = counts[(distance >= lo) & (distance < hi)]
        row = {"distance_m": [float(lo), float(hi)], "frames": int(len(sel))}
        if len(sel):
            row.update(mean=float(sel.mean()), median=float(np.median(sel)), min=int(sel.min()), max=int(sel.max()))
        rows.append(row)
    return rows


def split_stats(counts: np.ndarray, distance: np.ndarray, edges: list[float]) -> dict:
    out = {"frames": int(len(counts)), "empty_frames": int(np.count_nonzero(counts == 0))}
    if len(counts):
        out.update(points_mean=float(counts.mean()), points_median=float(np.median(counts)),
                   points_min=int(counts.min()), points_max=int(counts.max()),
                   frames_over_512=int(np.count_nonzero(counts > 512)),
                   distance_mean=float(distance.mean()))
    out["by_distance"] = points_by_distance(counts, distance, edges)
    return out


def plot_points(data: dict[str, tuple[np.ndarray, np.ndarray]], edges: list[float], path: str | Path) -> None:
    """Histogram of points per frame, and points against distance with per-bin means, per split."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    top = max([int(c.max()) for c, _ in data.values() if len(c)] + [1])
    bins = np.linspace(0, top + 1, 41)
    for split, (counts, distance) in data.items():
        if not len(counts):
            continue
        ax0.hist(counts, bins=bins, alpha=0.6, label=f"{split} ({len(counts)} frames)")
        ax1.scatter(distance, counts, s=3, alpha=0.3, label=split)
        rows = points_by_distance(counts, distance, edges)
        mids = [np.mean(r["distance_m"]) for r in rows if r["frames"]]
        means = [r["mean"] for r in rows if r["frames"]]
        ax1.plot(mids, means, "o-", lw=2, label=f"{split} mean per bin")
    ax0.set_xlabel("points on the person per frame")
    ax0.set_ylabel("frames")
    ax0.legend()
    ax1.set_xlabel("horizontal distance to the pelvis (m)")
    ax1.set_ylabel("points per frame")
    ax1.legend()
    fig.tight_layout()
    save_png(fig, path, dpi=110)


def plot_scans(examples: list[dict], path: str | Path) -> None:
    """Each example's crop (red) on its labelled body (grey vertices), seen from the sensor and from the side.

    An example holds `points` (N, 3), `vertices` (V, 3) in the sensor frame, `up`
    (the site's vertical in the sensor frame) and a `title`.
    """
    save_png(scans_figure(examples), path, dpi=110)


def scans_figure(examples: list[dict]):
    """The figure of plot_scans."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MultipleLocator

    n = max(len(examples), 1)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 7), squeeze=False)
    views = []
    for ex in examples:
        up = np.asarray(ex["up"], dtype=np.float64)
        verts, pts = ex["vertices"], ex["points"]
        centre = verts.mean(axis=0)
        sight = centre - (centre @ up) * up
        sight /= np.linalg.norm(sight)
        side = np.cross(up, sight)
        views.append([((verts - centre) @ h, (verts - centre) @ up, (pts - centre) @ h, (pts - centre) @ up)
                      for h in (side, sight)])
    # One scale for every panel, ticks every 0.5 m: bodies compare by size, and the
    # labels of a narrow body's axis do not run into each other.
    reach = max([np.abs(np.concatenate([v[0], v[2]])).max() for ex in views for v in ex] + [0.5]) + 0.05
    low = min([np.concatenate([v[1], v[3]]).min() for ex in views for v in ex] + [-1.0]) - 0.05
    high = max([np.concatenate([v[1], v[3]]).max() for ex in views for v in ex] + [1.0]) + 0.05
    for i, (ex, panels) in enumerate(zip(examples, views)):
        for row, ((hv, vv, hp, vp), h_name) in enumerate(zip(panels, ("across (m)", "along the line of sight (m)"))):
            ax = axes[row, i]
            ax.scatter(hv, vv, s=0.2, c="0.7")
            if len(hp):
                ax.scatter(hp, vp, s=6, c="tab:red")
            ax.set_xlim(-reach, reach)
            ax.set_ylim(low, high)
            ax.set_aspect("equal")
            ax.xaxis.set_major_locator(MultipleLocator(0.5))
            ax.yaxis.set_major_locator(MultipleLocator(0.5))
            ax.set_xlabel(h_name)
            if row == 0:
                ax.set_title(ex["title"], fontsize=9)
    fig.tight_layout()
    return fig
