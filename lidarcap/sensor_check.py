"""Does the simulated sensor see people like the real one? Points per person against distance.

Real side, one of:
- a KITTI object root (a folder with `label_2/`, `calib/`, `velodyne/`, or those under
  `training/`): every Pedestrian box, moved into the velodyne frame by the convention of
  reference/formats.md §1.4, with its points counted by the strict in-box test (no margin,
  no ground cut: the count the reference tables quote);
- a prepared crop file (`lidarcap data prepare kitti|waymo`); each real (not end-padding)
  frame gives its distance (horizontal range to the box centre) and its point count (the
  raw crop, before the 512-point rule; `points_num` caps at 512 and is used only when a
  file has no `raw_points`). Such a file keeps no box, so the simulated person there is
  the mean body at a random heading.

Simulated side: the same sensor preset (HDL-64E for KITTI, Waymo TOP), scanning the
body alone (no ground or occluders) with the preset's default noise, `draws` times per
real crop, each draw seeded on its own and in an outfit of its own (a reflectivity per
clothing region from the simulator's default ranges: the real clothes are unknown).

Against a KITTI box the simulated person is matched to the box: its stature (rest
height) is the box height, solved along the first shape direction; it faces the box
heading; its pose is drawn from the walking (1.0-1.5 m/s) and standing library frames
whose footprint (extent along and across the heading) is nearest the box's length and
width; it stands on the box bottom with its footprint centred on the box centre. All
its returns are counted: annotators draw the box round the whole person, though tightly
(000000's person has 28 returns within 0.1 m outside its box, about as many as its box
holds below the ankles), while cutting the simulated body by a box drawn for another
body would count its footprint mismatch as missing returns; the in-box count of the
simulated returns is reported beside it. Against a prepared file each draw takes a
frame of those clips, a uniform heading and a bearing in `azimuth_deg`, and puts the
pelvis at the crop's distance with the lowest vertex on the ground (z = −height).

Both sides are summarised per distance bin (`bin_m` wide) by the median count,
plus the simulated median at each real crop's own distance. With boxes, the figure
also moves each matched person along its own line of sight (same heading relative to
it, same ground height) over 5–45 m: the simulated band (5th–95th percentile of the
draws) against the real points.

`dataset_spread` compares the points per frame of split files (simulated, or prepared
LiDARHuman26M) with the dataset's published mean and range (docs/realism.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from common.atomic import write_bytes, write_text
from common.errors import InputError
from common.figures import png_bytes

# Sensor height above the ground when the file does not record it (m).
DEFAULT_HEIGHTS = {"velodyne-hdl-64e": 1.73, "waymo-top": 2.18}
SENSORS = tuple(DEFAULT_HEIGHTS)
# Walking at 1.0, 1.2 and 1.5 m/s (pedestrians' usual range) and standing.
MOTIONS = (("walking", {"speed": 0.8}), ("walking", {"speed": 1.0}), ("walking", {"speed": 1.3}),
           ("looking_around", {}))
# Library frames per box whose footprint is nearest the box's (of 4 × 20 candidates).
POSES_PER_BOX = 8
# Statures the first shape direction reaches: β₀ in [−BETA_LIMIT, BETA_LIMIT].
BETA_LIMIT = 5.0
# Distances of the band in the figure (m).
BAND_DISTANCES = np.arange(5.0, 45.1, 2.5)
BAND_DRAWS = 12


@dataclasses.dataclass(frozen=True)
class Box:
    """A labelled person's box in the sensor frame (x forward, y left, z up)."""
    center: np.ndarray   # (3,) geometric centre, m
    size: np.ndarray     # (3,) length along the heading, width across it, height, m
    yaw: float           # heading about +z from +x, rad (the way the person faces)


@dataclasses.dataclass
class SensorCheck:
    metrics: dict
    table: str
    files: list[Path]


def kitti_boxes(root: str | Path) -> dict:
    """ids, Box list and strict in-box point counts of every Pedestrian of a KITTI object root."""
    from realdata.boxes import check_box, horizontal_range, in_box_mask
    from realdata.kitti import SENSOR_HEIGHT_M, read_calib, read_object_labels, read_velodyne

    root = Path(root)
    base = next((d for d in (root, root / "training") if (d / "label_2").is_dir()), None)
    if base is None:
        raise InputError(f"{root}: expected a KITTI object root with label_2/ in it or in {root / 'training'}")
    ids, boxes, counts = [], [], []
    for label_path in sorted((base / "label_2").glob("*.txt")):
        labels = [lab for lab in read_object_labels(label_path) if lab.type == "Pedestrian"]
        if not labels:
            continue
        calib = read_calib(base / "calib" / label_path.name)
        scan = read_velodyne(base / "velodyne" / f"{label_path.stem}.bin")
        for lab in labels:
            center, size, yaw = lab.velo_box(calib)
            check_box(center, size, yaw, f"{label_path}:{lab.line}: {lab.type}")
            ids.append(f"{label_path.stem}/{lab.line}")
            boxes.append(Box(center=center, size=size, yaw=float(yaw)))
            counts.append(float(in_box_mask(scan, center, size, yaw).sum()))
    if not boxes:
        raise InputError(f"{base / 'label_2'}: no Pedestrian label found")
    return {"ids": ids, "boxes": boxes, "count": np.array(counts),
            "distance": horizontal_range(np.stack([b.center for b in boxes])), "height": SENSOR_HEIGHT_M,
            "capped": False}


def real_counts(path: str | Path) -> dict:
    """distance (N,), count (N,) of the real crops of a prepared file or a KITTI object root,
    the sensor height and, for a KITTI root, the boxes."""
    path = Path(path)
    if path.is_dir():
        return kitti_boxes(path)
    import h5py

    from common.layout import read_split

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
            "capped": "raw_points" not in extra, "boxes": None, "ids": None}


def stature(body, betas: np.ndarray | None = None) -> float:
    """Rest (T-pose) height of the body: the vertical extent of its vertices (SMPL y), m."""
    return float(np.ptp(body.rest_vertices(betas)[:, 1]))


def solve_betas(body, height: float) -> np.ndarray:
    """Betas (only β₀ non-zero) whose rest height is `height`, by bisection along the first
    shape direction (the stature rises monotonically along it)."""
    def f(b0: float) -> float:
        return stature(body, np.array([b0])) - height

    lo, hi = -BETA_LIMIT, BETA_LIMIT
    if not f(lo) <= 0 <= f(hi):
        raise InputError(f"box height {height:.3f} m: the body's statures along its first shape direction "
                         f"span {f(lo) + height:.3f}–{f(hi) + height:.3f} m (β₀ in ±{BETA_LIMIT:g})")
    while hi - lo > 1e-6:   # ~0.1 µm of stature
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    betas = np.zeros(body.num_betas)
    betas[0] = 0.5 * (lo + hi)
    return betas


def _poses(body, seed: int, betas: np.ndarray | None = None) -> np.ndarray:
    """Library frames (walking and standing) as (K, 72) poses with the root turn removed
    (facing is set by the caller)."""
    from motions.library import make_clip

    poses = np.concatenate([make_clip(kind, seconds=2.0, fps=10.0, seed=seed, body=body, betas=betas,
                                      **style).pose for kind, style in MOTIONS])
    poses[:, :3] = 0.0
    return poses


def _front_rotation(yaw: float) -> np.ndarray:
    """SMPL world (Y up) → sensor frame, turned so that the body's front (SMPL +Z at a
    zero root) points along `yaw` about +z."""
    from motions.rotations import rotation_about
    from simulate.frames import YUP_TO_ZUP, facing_yaw

    return rotation_about("z", math.degrees(yaw - facing_yaw(np.zeros(3)))) @ YUP_TO_ZUP


def footprints(vertices: np.ndarray) -> np.ndarray:
    """(K, 2) extents along the front (SMPL z) and across it (SMPL x) of (K, V, 3) posed
    vertices at a zero root."""
    return np.stack([np.ptp(vertices[..., 2], axis=-1), np.ptp(vertices[..., 0], axis=-1)], axis=-1)


def box_transform(vertices: np.ndarray, box: Box) -> tuple[np.ndarray, np.ndarray]:
    """(R, t), x_sensor = R x + t, for (V, 3) SMPL-world vertices of a zero-root pose: facing
    the box heading, footprint centred on the box centre, lowest vertex on the box bottom."""
    from realdata.boxes import rot_z

    R = _front_rotation(box.yaw)
    v = vertices @ R.T
    local = v @ rot_z(-box.yaw).T    # along / across the heading
    mid = rot_z(box.yaw) @ np.array([*(0.5 * (local.min(axis=0) + local.max(axis=0)))[:2], 0.0])
    return R, np.array([box.center[0] - mid[0], box.center[1] - mid[1],
                        box.center[2] - 0.5 * box.size[2] - v[:, 2].min()])


def place_in_box(vertices: np.ndarray, box: Box) -> np.ndarray:
    R, t = box_transform(vertices, box)
    return vertices @ R.T + t


@dataclasses.dataclass
class MatchedBody:
    """The body shaped and posed for one box."""
    betas: np.ndarray
    stature_m: float
    vertices: np.ndarray   # (POSES_PER_BOX, V, 3) SMPL world, zero root
    footprint: np.ndarray  # (POSES_PER_BOX, 2) m


def match_body(body, box: Box, seed: int) -> MatchedBody:
    """Betas for the box height and the library poses whose footprint is nearest the box's."""
    betas = solve_betas(body, float(box.size[2]))
    poses = _poses(body, seed, betas)
    verts = body.forward(poses, np.broadcast_to(betas, (len(poses), len(betas)))).vertices
    fp = footprints(verts)
    best = np.argsort(np.linalg.norm(fp - box.size[None, :2], axis=1), kind="stable")[:POSES_PER_BOX]
    return MatchedBody(betas=betas, stature_m=stature(body, betas), vertices=verts[best], footprint=fp[best])


class Outfits:
    """A fresh outfit per draw: a near-infrared reflectivity per clothing region, drawn from
    the simulator's default ranges (simulate.reflectivity), as nothing is known of the real
    person's clothes."""

    def __init__(self, body):
        from motions.parts import HEAD, clothing_regions
        from simulate.reflectivity import ClothingConfig

        self.cfg = ClothingConfig()
        self.regions = clothing_regions(body.faces, body.data.weights, body.rest_vertices(),
                                        body.rest_joints()[HEAD])

    def draw(self, rs: np.random.Generator) -> np.ndarray:
        """(F,) reflectivity per body triangle."""
        from simulate.reflectivity import draw_outfits, triangle_reflectivity

        return triangle_reflectivity(self.regions, draw_outfits(self.cfg, 1, rs)[0])


def _box_counts(sensor, body, outfits: Outfits, match: MatchedBody, box: Box, draws: int,
                rs: np.random.Generator) -> np.ndarray:
    """(draws, 2): the body's returns, and those of them inside the box."""
    from realdata.boxes import in_box_mask
    from simulate import scan_mesh

    out = np.zeros((draws, 2))
    for k in range(draws):
        v = place_in_box(match.vertices[rs.integers(len(match.vertices))], box)
        scan = scan_mesh(sensor, v, body.faces, noise=True, seed=int(rs.integers(1 << 31)),
                         reflectivity=outfits.draw(rs))
        pts = scan.points[scan.label == 0]
        out[k] = len(pts), in_box_mask(pts, box.center, box.size, box.yaw).sum()
    return out


def simulate_box_counts(sensor_name: str, boxes: list[Box], *, draws: int = 32, seed: int = 0,
                        body: str = "free", progress: bool = True) -> tuple[np.ndarray, list[MatchedBody]]:
    """(len(boxes), draws, 2) point counts (all the body's returns, those inside the box) of
    the sensor for people matched to the boxes."""
    from tqdm import tqdm

    from motions.body import load_body_model
    from simulate import load_sensor

    sensor = load_sensor(sensor_name)
    bm = load_body_model(body)
    outfits = Outfits(bm)
    rs = np.random.default_rng(seed)
    out, matches = np.zeros((len(boxes), draws, 2)), []
    for i in tqdm(range(len(boxes)), desc="simulate", unit="box", disable=not progress, leave=False):
        matches.append(match_body(bm, boxes[i], seed))
        out[i] = _box_counts(sensor, bm, outfits, matches[-1], boxes[i], draws, rs)
    return out, matches


def moved_box(box: Box, distance: float) -> Box:
    """The box moved along its line of sight to `distance` (horizontal), with the same
    heading relative to that line and the same height."""
    scale = distance / math.hypot(box.center[0], box.center[1])
    return Box(center=np.array([box.center[0] * scale, box.center[1] * scale, box.center[2]]),
               size=box.size, yaw=box.yaw)


def band_counts(sensor_name: str, boxes: list[Box], matches: list[MatchedBody], distances: np.ndarray, *,
                draws: int = BAND_DRAWS, seed: int = 0, body: str = "free") -> np.ndarray:
    """(len(boxes), len(distances), draws) returns of each matched person moved along its line of sight."""
    from motions.body import load_body_model
    from simulate import load_sensor

    sensor = load_sensor(sensor_name)
    bm = load_body_model(body)
    outfits = Outfits(bm)
    rs = np.random.default_rng(seed + 1)
    return np.array([[_box_counts(sensor, bm, outfits, m, moved_box(b, float(d)), draws, rs)[:, 0]
                      for d in distances]
                     for b, m in zip(boxes, matches)])


def simulate_counts(sensor_name: str, distances: np.ndarray, height: float, *, draws: int = 8, seed: int = 0,
                    azimuth_deg: tuple[float, float] = (-40.0, 40.0), body: str = "free",
                    progress: bool = True) -> np.ndarray:
    """(len(distances), draws) body point counts of the sensor for the mean body at those
    distances, random heading (no box known)."""
    from tqdm import tqdm

    from motions.body import load_body_model
    from simulate import load_sensor, scan_mesh

    sensor = load_sensor(sensor_name)
    bm = load_body_model(body)
    outfits = Outfits(bm)
    poses = _poses(bm, seed)
    out = np.zeros((len(distances), draws))
    rs = np.random.default_rng(seed)
    for i in tqdm(range(len(distances)), desc="simulate", unit="distance", disable=not progress, leave=False):
        for k in range(draws):
            res = bm.forward(poses[rs.integers(len(poses))][None])
            R = _front_rotation(rs.uniform(-math.pi, math.pi))
            v = res.vertices[0] @ R.T
            pelvis = res.joints[0, 0] @ R.T
            az = math.radians(rs.uniform(*azimuth_deg))
            v = v + np.array([distances[i] * math.cos(az) - pelvis[0], distances[i] * math.sin(az) - pelvis[1],
                              -height - v[:, 2].min()])
            scan = scan_mesh(sensor, v, bm.faces, noise=True, seed=int(rs.integers(1 << 31)),
                             reflectivity=outfits.draw(rs))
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
                title: str, band: dict | None = None) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    if band is not None:
        for k, (label, counts) in enumerate(zip(band["labels"], band["counts"])):
            color = plt.cm.tab10(k % 10)
            lo, mid, hi = np.percentile(counts, [5, 50, 95], axis=-1)
            ax.fill_between(band["distance"], np.maximum(lo, 0.5), np.maximum(hi, 0.5), color=color, alpha=0.2,
                            lw=0)
            ax.plot(band["distance"], np.maximum(mid, 0.5), color=color, lw=1.5,
                    label=f"simulated, matched to {label} (median, 5–95 %)")
    ax.scatter(sim_d, sim_c, s=8, alpha=0.3, color="tab:blue" if band is None else "tab:gray",
               label="simulated draws at the real distances")
    ax.scatter(real["distance"], real["count"], s=40, color="black", marker="x", zorder=5, label="real crops")
    if band is None:
        for rows, color, label in ((bins_sim, "tab:blue", "simulated median"), (bins_real, "tab:red", "real median")):
            x = [(r["lo"] + r["hi"]) / 2 for r in rows if r["median"] is not None]
            y = [r["median"] for r in rows if r["median"] is not None]
            ax.plot(x, y, "-o", color=color, label=label, lw=2, ms=4)
    ax.set_yscale("log")
    ax.set_xlabel("horizontal distance to the sensor (m)")
    ax.set_ylabel("points on the person")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return png_bytes(fig)


def sensor_check(real_path: str | Path, sensor_name: str, out: str | Path, *, height: float | None = None,
                 draws: int = 8, bin_m: float = 2.0, seed: int = 0,
                 azimuth_deg: tuple[float, float] = (-40.0, 40.0), progress: bool = True,
                 band: bool = True) -> SensorCheck:
    if sensor_name not in SENSORS:
        raise InputError(f"--sensor: expected one of {list(SENSORS)}, got {sensor_name!r}")
    if draws < 1 or not bin_m > 0:
        raise InputError(f"--draws must be at least 1 and --bin positive, got {draws} and {bin_m}")
    real = real_counts(real_path)
    boxes = real["boxes"]
    h = height if height is not None else real["height"] if real["height"] is not None \
        else DEFAULT_HEIGHTS[sensor_name]
    band_data = None
    if boxes is not None:
        # The boxes place the person relative to the sensor; no sensor height is needed.
        both, matches = simulate_box_counts(sensor_name, boxes, draws=draws, seed=seed, progress=progress)
        sim, in_box = both[..., 0], both[..., 1]
        if band:
            band_data = {"distance": BAND_DISTANCES, "labels": real["ids"],
                         "counts": band_counts(sensor_name, boxes, matches, BAND_DISTANCES, seed=seed)}
    else:
        sim = simulate_counts(sensor_name, real["distance"], h, draws=draws, seed=seed, azimuth_deg=azimuth_deg,
                              progress=progress)
    sim_d = np.repeat(real["distance"], draws)
    lo = math.floor(real["distance"].min() / bin_m) * bin_m
    hi = (math.floor(real["distance"].max() / bin_m) + 1) * bin_m
    edges = np.arange(lo, hi + bin_m / 2, bin_m)
    bins_real = binned_medians(real["distance"], real["count"], edges)
    bins_sim = binned_medians(sim_d, sim.reshape(-1), edges)
    per_crop = []
    for i, (d, c, s) in enumerate(zip(real["distance"], real["count"], sim)):
        row = {"distance": round(float(d), 3), "real": float(c), "sim_median": float(np.median(s)),
               "sim_min": float(s.min()), "sim_max": float(s.max()),
               "ratio": round(float(np.median(s) / c), 3) if c else None}
        if boxes is not None:
            b, m = boxes[i], matches[i]
            row.update({"id": real["ids"][i], "sim_in_box_median": float(np.median(in_box[i])),
                        "box_size_m": [round(float(x), 3) for x in b.size],
                        "box_yaw_rad": round(b.yaw, 4), "betas0": round(float(m.betas[0]), 3),
                        "stature_m": round(m.stature_m, 4),
                        "pose_footprint_m": [round(float(x), 3) for x in np.median(m.footprint, axis=0)]})
        per_crop.append(row)
    ratios = [r["ratio"] for r in per_crop if r["ratio"] is not None]
    report = {
        "real": str(real_path), "sensor": sensor_name,
        "matched_to_boxes": boxes is not None,
        "sensor_height_m": None if boxes is not None else h,
        "height_from": "boxes" if boxes is not None else "argument" if height is not None
        else "file" if real["height"] is not None else "preset",
        "draws_per_crop": draws, "seed": seed, "motions": list(MOTIONS),
        "real_counts_capped_at_512": real["capped"], "frames": len(per_crop),
        "median_ratio_sim_over_real": round(float(np.median(ratios)), 3) if ratios else None,
        "bins": [{"lo": r["lo"], "hi": r["hi"], "real_n": r["n"], "real_median": r["median"],
                  "sim_n": s["n"], "sim_median": s["median"]} for r, s in zip(bins_real, bins_sim)],
        "per_crop": per_crop,
    }
    if boxes is None:
        report["azimuth_deg"] = list(azimuth_deg)
    if band_data is not None:
        report["band"] = {"distance": band_data["distance"].tolist(), "draws": BAND_DRAWS,
                          "median": {k: np.median(c, axis=-1).tolist()
                                     for k, c in zip(band_data["labels"], band_data["counts"])}}
    lines = ["| distance bin (m) | real crops | real median | sim draws | sim median |",
             "|---|---:|---:|---:|---:|"]
    fmt = lambda v: "–" if v is None else f"{v:.0f}"  # noqa: E731
    for b in report["bins"]:
        if b["real_n"]:
            lines.append(f"| {b['lo']:g}–{b['hi']:g} | {b['real_n']} | {fmt(b['real_median'])} | {b['sim_n']} | "
                         f"{fmt(b['sim_median'])} |")
    table = "\n".join(lines) + "\n"
    if len(per_crop) <= 20:
        table += ("\n| crop distance (m) | real points | sim median (min–max) | sim / real |\n|---:|---:|---:|---:|\n"
                  + "".join(f"| {r['distance']:.2f} | {r['real']:.0f} | {r['sim_median']:.0f} "
                            f"({r['sim_min']:.0f}–{r['sim_max']:.0f}) | {fmt_ratio(r['ratio'])} |\n"
                            for r in per_crop))
    out = Path(out)
    files = [out / "sensor_check.json", out / "sensor_check.md", out / "points_vs_distance.png"]
    if boxes is not None:
        what = f"{sensor_name}: KITTI boxes of {Path(real_path).name}/ vs the body matched to each box"
        how = ("body matched to each box (stature = box height via β₀, facing = box heading, walking/standing "
               "frames nearest the box footprint, on the box bottom), all its returns counted (those inside the "
               "box too, as sim_in_box_median in sensor_check.json)")
    else:
        what = f"{sensor_name} at {h:.2f} m: real crops of {Path(real_path).name} vs the free body"
        how = "mean body, random heading and bearing, pelvis at the crop's distance, on the ground"
    title = f"{what} ({draws} draws per crop)"
    write_text(files[0], json.dumps(report, indent=2) + "\n")
    write_text(files[1], f"# Sensor check: {title}\n\n{table}\nSimulation: body only (no ground or occluders), "
                         f"default noise of the preset; {how}. The median ratio sim/real is "
                         f"{fmt_ratio(report['median_ratio_sim_over_real'])}.\n")
    write_bytes(files[2], plot_curves(real, sim_d, sim.reshape(-1), bins_real, bins_sim, title, band_data))
    return SensorCheck(metrics=report, table=table, files=files)


def fmt_ratio(ratio: float | None) -> str:
    return "–" if ratio is None else f"{ratio:.2f}"


# LiDARHuman26M's own figures (Li et al., CVPR 2022; reference/lidarcap.md §9): 26,414,383
# points on the performers in 184,048 frames, and "from 30 to 450" points on one person.
PAPER_MEAN_POINTS = 143.5
PAPER_RANGE = (30.0, 450.0)
SPREAD_PERCENTILES = (1, 5, 50, 95, 99)


def frame_counts(paths: list[str | Path]) -> tuple[np.ndarray, np.ndarray]:
    """Points per frame (the raw crop, before the 512-point rule) and distance of the real
    (not padding) frames of simulated or prepared split files."""
    from common.layout import read_split

    counts, dist = [], []
    for path in paths:
        d = read_split(path, ["raw_points", "distance", "is_pad"])
        keep = ~d["is_pad"].astype(bool)
        counts.append(np.array([len(p) for p in d["raw_points"]], dtype=np.float64)[keep])
        dist.append(d["distance"][keep])
    return np.concatenate(counts), np.concatenate(dist)


def table_weights(distance: np.ndarray, edges: list[float], shares: list[float]) -> np.ndarray:
    """Per-frame weights that give each distance bin [edges[k], edges[k+1]) its share of the
    frames (summing to 1), whatever mix the frames were drawn from; 0 outside the table and in
    a bin without frames, whose share is then left out."""
    edges_a, shares_a = np.asarray(edges, dtype=np.float64), np.asarray(shares, dtype=np.float64)
    k = np.searchsorted(edges_a, distance, side="right") - 1
    inside = (k >= 0) & (k < len(shares_a))
    n = np.bincount(k[inside], minlength=len(shares_a))
    w = np.zeros(len(distance))
    w[inside] = shares_a[k[inside]] / n[k[inside]]
    return w / w.sum() if w.sum() > 0 else w


def weighted_percentiles(values: np.ndarray, weights: np.ndarray, q: tuple[float, ...]) -> list[float]:
    """The smallest value whose cumulative weight reaches q % (inverted CDF)."""
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order]) / weights.sum()
    return [float(values[order][min(np.searchsorted(cum, p / 100.0 - 1e-12), len(values) - 1)]) for p in q]


def dataset_spread(paths: list[str | Path], out: str | Path, *, edges: list[float] | None = None,
                   shares: list[float] | None = None, title: str = "") -> SensorCheck:
    """Points per frame of split files against LiDARHuman26M's mean and range, weighted to its
    distance table (so a run drawn uniformly over distance samples the table's rare near and
    far ends well and still stands for the dataset's mix). Writes spread.json, spread.md and
    points_spread.png to `out`."""
    from simulate.scene import DISTANCE_TABLE_EDGES, DISTANCE_TABLE_SHARES

    edges = list(DISTANCE_TABLE_EDGES if edges is None else edges)
    shares = list(DISTANCE_TABLE_SHARES if shares is None else shares)
    counts, dist = frame_counts(paths)
    if len(counts) == 0:
        raise InputError(f"{[str(p) for p in paths]}: no frames")
    w = table_weights(dist, edges, shares)
    if w.sum() == 0:
        raise InputError(f"no frame lies within the distance table {edges[0]:g}-{edges[-1]:g} m")
    pct = weighted_percentiles(counts, w, SPREAD_PERCENTILES)
    bins = []
    for lo, hi, share in zip(edges[:-1], edges[1:], shares):
        c = counts[(dist >= lo) & (dist < hi)]
        row = {"lo": lo, "hi": hi, "share_pct": share, "frames": int(len(c))}
        if len(c):
            row.update({"mean": round(float(c.mean()), 1), "min": float(c.min()), "max": float(c.max()),
                        **{f"p{p}": float(v) for p, v in zip((1, 99), np.percentile(c, [1, 99]))}})
        bins.append(row)
    mean = float(np.sum(w * counts))
    report = {
        "files": [str(p) for p in paths], "frames": int(len(counts)),
        "frames_outside_table": int(np.sum(w == 0)),
        "weighted_to": {"edges_m": edges, "shares_pct": shares},
        "mean": round(mean, 1), "paper_mean": PAPER_MEAN_POINTS,
        "mean_ratio": round(mean / PAPER_MEAN_POINTS, 3),
        "percentiles": {f"p{p}": v for p, v in zip(SPREAD_PERCENTILES, pct)},
        "min": float(counts.min()), "max": float(counts.max()), "paper_range": list(PAPER_RANGE),
        "share_below_paper_min": round(float(w[counts < PAPER_RANGE[0]].sum()), 4),
        "share_above_paper_max": round(float(w[counts > PAPER_RANGE[1]].sum()), 4),
        "bins": bins,
    }
    lines = [f"Points per frame, weighted to the distance table: mean {report['mean']:.1f} "
             f"(paper {PAPER_MEAN_POINTS}, ratio {report['mean_ratio']:.2f}); "
             + ", ".join(f"p{p} {v:.0f}" for p, v in zip(SPREAD_PERCENTILES, pct))
             + f"; min {report['min']:.0f}, max {report['max']:.0f} (paper: {PAPER_RANGE[0]:.0f} to "
             f"{PAPER_RANGE[1]:.0f}); {100 * report['share_below_paper_min']:.1f} % of frames below "
             f"{PAPER_RANGE[0]:.0f}, {100 * report['share_above_paper_max']:.1f} % above {PAPER_RANGE[1]:.0f}.",
             "", "| distance (m) | table share (%) | frames | mean | min | p1 | p99 | max |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for b in bins:
        vals = [b.get(k) for k in ("mean", "min", "p1", "p99", "max")]
        lines.append(f"| {b['lo']:g}–{b['hi']:g} | {b['share_pct']:g} | {b['frames']} | "
                     + " | ".join("–" if v is None else f"{v:.0f}" for v in vals) + " |")
    table = "\n".join(lines) + "\n"
    out = Path(out)
    files = [out / "spread.json", out / "spread.md", out / "points_spread.png"]
    write_text(files[0], json.dumps(report, indent=2) + "\n")
    write_text(files[1], f"# Points per frame against LiDARHuman26M{': ' + title if title else ''}\n\n{table}")
    write_bytes(files[2], _plot_spread(counts, dist, w, report, edges, title))
    return SensorCheck(metrics=report, table=table, files=files)


def _plot_spread(counts: np.ndarray, dist: np.ndarray, w: np.ndarray, report: dict, edges: list[float],
                 title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=110)
    top = max(500.0, float(counts.max()) * 1.05)
    ax0.hist(counts, bins=np.arange(0, top + 10, 10), weights=100 * w, color="tab:blue", alpha=0.7,
             label=f"simulated ({len(counts)} frames, weighted to the distance table)")
    ax0.axvspan(*PAPER_RANGE, color="tab:green", alpha=0.12, label="paper: 30 to 450 points per person")
    ax0.axvline(PAPER_MEAN_POINTS, color="tab:green", lw=2, label=f"paper mean {PAPER_MEAN_POINTS}")
    ax0.axvline(report["mean"], color="tab:blue", lw=2, ls="--", label=f"simulated mean {report['mean']:.1f}")
    ax0.set_xlabel("points on the person per frame")
    ax0.set_ylabel("share of frames (%)")
    # Log scale down to one frame of the least weight: the spread is in the tails.
    ax0.set_yscale("log")
    ax0.set_ylim(bottom=50 * w[w > 0].min())
    ax0.legend(fontsize=7)
    ax1.scatter(dist, counts, s=3, alpha=0.2, color="tab:blue", label="simulated frames")
    for b in report["bins"]:
        if b["frames"]:
            x = 0.5 * (b["lo"] + b["hi"])
            ax1.plot([x, x], [b["p1"], b["p99"]], color="black", lw=2)
            ax1.plot(x, b["mean"], "o", color="black", ms=4)
    ax1.plot([], [], "-o", color="black", ms=4, label="per-bin mean, 1-99 %")
    ax1.axhspan(*PAPER_RANGE, color="tab:green", alpha=0.12, label="paper: 30 to 450; < 30 at the far end")
    ax1.set_yscale("log")
    ax1.set_xlim(edges[0] - 0.5, edges[-1] + 0.5)
    ax1.set_xlabel("horizontal distance to the pelvis (m)")
    ax1.set_ylabel("points per frame")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return png_bytes(fig)
