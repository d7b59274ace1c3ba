"""Does the simulated sensor see people like the real one? Points per person against distance.

Real side: a prepared crop file (`lidarcap data prepare kitti|waymo`); each real
(not end-padding) frame gives its distance (horizontal range to the box centre) and
its point count (the raw crop, before the 512-point rule; `points_num` caps at 512
and is used only when a file has no `raw_points`).

Simulated side: the same sensor preset (HDL-64E for KITTI, Waymo TOP) at the real
sensor height (the file's `sensor_height`, else the preset's vehicle mount: KITTI
1.73 m, Waymo TOP ~2.18 m), scanning the free body at every real crop's distance,
`draws` times per crop. Each draw takes a frame of a walking or standing library
clip, a uniform heading and a bearing in `azimuth_deg`, puts the pelvis at the
distance (horizontal, from the sensor axis) with the lowest vertex on the ground
(z = −height), and counts the body's returns with the preset's default noise
(range noise, detection fall-off, seeded per draw). The body alone is scanned: no
ground, no occluders, so the simulation gives what an unoccluded person would.

Both sides are summarised per distance bin (`bin_m` wide) by the median count,
plus the simulated median at each real crop's own distance.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np

from common.atomic import write_bytes, write_text
from common.errors import InputError

# Sensor height above the ground when the file does not record it (m).
DEFAULT_HEIGHTS = {"velodyne-hdl-64e": 1.73, "waymo-top": 2.18}
SENSORS = tuple(DEFAULT_HEIGHTS)
MOTIONS = ("walking", "looking_around")


@dataclasses.dataclass
class SensorCheck:
    metrics: dict
    table: str
    files: list[Path]


def real_counts(path: str | Path) -> dict[str, np.ndarray | float | None]:
    """distance (N,), count (N,) of the real frames of a prepared file, and its sensor height."""
    import h5py

    from common.layout import read_split

    path = Path(path)
    d = read_split(path, ["points_num"])
    with h5py.File(path, "r") as h5:
        present = set(h5.keys())
    for key in ("distance", "is_pad"):
        if key not in present:
            raise InputError(f"{path}: dataset '{key}' is missing; expected a file of `lidarcap data prepare`")
    extra = read_split(path, ["distance", "is_pad"] + [k for k in ("raw_points", "sensor_height") if k in present])
    real = ~extra["is_pad"].astype(bool)
    if "raw_points" in extra:
        counts = np.array([len(p) for p in extra["raw_points"]], dtype=np.float64)
    else:
        counts = d["points_num"].astype(np.float64)
    height = None
    if "sensor_height" in extra:
        h = extra["sensor_height"][real]
        height = float(np.median(h[np.isfinite(h)])) if np.isfinite(h).any() else None
    dist = extra["distance"][real]
    if not np.all(np.isfinite(dist)) or len(dist) == 0:
        raise InputError(f"{path}: dataset 'distance': expected finite distances for the real frames")
    return {"distance": dist, "count": counts[real], "height": height,
            "capped": "raw_points" not in extra}


def _poses(body, seed: int) -> np.ndarray:
    """Library frames (walking and standing) as (K, 72) poses, clip-world (Y up)."""
    from motions.library import make_clip

    poses = [make_clip(kind, seconds=2.0, fps=10.0, seed=seed, body=body).pose for kind in MOTIONS]
    return np.concatenate(poses)


def simulate_counts(sensor_name: str, distances: np.ndarray, height: float, *, draws: int = 8, seed: int = 0,
                    azimuth_deg: tuple[float, float] = (-40.0, 40.0), body: str = "free",
                    progress: bool = True) -> np.ndarray:
    """(len(distances), draws) body point counts of the sensor for people at those distances."""
    from tqdm import tqdm

    from motions.body import load_body_model
    from motions.rotations import rotation_about
    from simulate import load_sensor, scan_mesh
    from simulate.frames import YUP_TO_ZUP

    sensor = load_sensor(sensor_name)
    bm = load_body_model(body)
    poses = _poses(bm, seed)
    out = np.zeros((len(distances), draws))
    rs = np.random.default_rng(seed)
    for i in tqdm(range(len(distances)), desc="simulate", unit="distance", disable=not progress, leave=False):
        for k in range(draws):
            pose = poses[rs.integers(len(poses))].copy()
            pose[:3] = 0.0   # facing set below; the clip's own root turn is not wanted
            res = bm.forward(pose[None])
            R = rotation_about("z", rs.uniform(-180.0, 180.0)) @ YUP_TO_ZUP
            v = res.vertices[0] @ R.T
            pelvis = res.joints[0, 0] @ R.T
            az = math.radians(rs.uniform(*azimuth_deg))
            v = v + np.array([distances[i] * math.cos(az) - pelvis[0], distances[i] * math.sin(az) - pelvis[1],
                              -height - v[:, 2].min()])
            scan = scan_mesh(sensor, v, bm.faces, noise=True, seed=int(rs.integers(1 << 31)))
            out[i, k] = int((scan.label == 0).sum())
    return out


def binned_medians(distance: np.ndarray, count: np.ndarray, edges: np.ndarray) -> list[dict]:
    """Median count and sample size per half-open bin [lo, hi)."""
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (distance >= lo) & (distance < hi)
        rows.append({"lo": float(lo), "hi": float(hi), "n": int(sel.sum()),
                     "median": float(np.median(count[sel])) if sel.any() else None})
    return rows


def plot_curves(real: dict, sim_d: np.ndarray, sim_c: np.ndarray, bins_real: list[dict], bins_sim: list[dict],
                title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.scatter(sim_d, sim_c, s=8, alpha=0.25, color="tab:blue", label="simulated draws")
    ax.scatter(real["distance"], real["count"], s=22, color="tab:red", marker="x", label="real crops")
    for rows, color, label in ((bins_sim, "tab:blue", "simulated median"), (bins_real, "tab:red", "real median")):
        x = [(r["lo"] + r["hi"]) / 2 for r in rows if r["median"] is not None]
        y = [r["median"] for r in rows if r["median"] is not None]
        ax.plot(x, y, "-o", color=color, label=label, lw=2, ms=4)
    ax.set_yscale("log")
    ax.set_xlabel("horizontal distance to the sensor (m)")
    ax.set_ylabel("points on the person")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def sensor_check(real_path: str | Path, sensor_name: str, out: str | Path, *, height: float | None = None,
                 draws: int = 8, bin_m: float = 2.0, seed: int = 0,
                 azimuth_deg: tuple[float, float] = (-40.0, 40.0), progress: bool = True) -> SensorCheck:
    if sensor_name not in SENSORS:
        raise InputError(f"--sensor: expected one of {list(SENSORS)}, got {sensor_name!r}")
    if draws < 1 or not bin_m > 0:
        raise InputError(f"--draws must be at least 1 and --bin positive, got {draws} and {bin_m}")
    real = real_counts(real_path)
    h = height if height is not None else real["height"] if real["height"] is not None \
        else DEFAULT_HEIGHTS[sensor_name]
    sim = simulate_counts(sensor_name, real["distance"], h, draws=draws, seed=seed, azimuth_deg=azimuth_deg,
                          progress=progress)
    sim_d = np.repeat(real["distance"], draws)
    lo = math.floor(real["distance"].min() / bin_m) * bin_m
    hi = (math.floor(real["distance"].max() / bin_m) + 1) * bin_m
    edges = np.arange(lo, hi + bin_m / 2, bin_m)
    bins_real = binned_medians(real["distance"], real["count"], edges)
    bins_sim = binned_medians(sim_d, sim.reshape(-1), edges)
    per_crop = [{"distance": float(d), "real": float(c), "sim_median": float(np.median(s)),
                 "sim_min": float(s.min()), "sim_max": float(s.max()), "ratio": float(np.median(s) / c) if c else None}
                for d, c, s in zip(real["distance"], real["count"], sim)]
    ratios = [r["ratio"] for r in per_crop if r["ratio"] is not None]
    report = {
        "real": str(real_path), "sensor": sensor_name, "sensor_height_m": h,
        "height_from": "argument" if height is not None else "file" if real["height"] is not None else "preset",
        "draws_per_crop": draws, "seed": seed, "azimuth_deg": list(azimuth_deg), "motions": list(MOTIONS),
        "real_counts_capped_at_512": real["capped"], "frames": len(per_crop),
        "median_ratio_sim_over_real": float(np.median(ratios)) if ratios else None,
        "bins": [{"lo": r["lo"], "hi": r["hi"], "real_n": r["n"], "real_median": r["median"],
                  "sim_n": s["n"], "sim_median": s["median"]} for r, s in zip(bins_real, bins_sim)],
        "per_crop": per_crop,
    }
    lines = ["| distance bin (m) | real crops | real median | sim draws | sim median |",
             "|---|---:|---:|---:|---:|"]
    fmt = lambda v: "–" if v is None else f"{v:.0f}"  # noqa: E731
    for b in report["bins"]:
        if b["real_n"]:
            lines.append(f"| {b['lo']:g}–{b['hi']:g} | {b['real_n']} | {fmt(b['real_median'])} | {b['sim_n']} | "
                         f"{fmt(b['sim_median'])} |")
    table = "\n".join(lines) + "\n"
    if len(per_crop) <= 20:
        table += ("\n| crop distance (m) | real points | sim median (min–max) |\n|---:|---:|---:|\n"
                  + "".join(f"| {r['distance']:.2f} | {r['real']:.0f} | {r['sim_median']:.0f} "
                            f"({r['sim_min']:.0f}–{r['sim_max']:.0f}) |\n" for r in per_crop))
    out = Path(out)
    files = [out / "sensor_check.json", out / "sensor_check.md", out / "points_vs_distance.png"]
    title = (f"{sensor_name} at {h:.2f} m: real crops of {Path(real_path).name} vs the free body "
             f"({draws} draws per crop)")
    write_text(files[0], json.dumps(report, indent=2) + "\n")
    write_text(files[1], f"# Sensor check: {title}\n\n{table}\nSimulation: body only (no ground or occluders), "
                         f"default noise of the preset; the median ratio sim/real is "
                         f"{report['median_ratio_sim_over_real']}.\n")
    write_bytes(files[2], plot_curves(real, sim_d, sim.reshape(-1), bins_real, bins_sim, title))
    return SensorCheck(metrics=report, table=table, files=files)
