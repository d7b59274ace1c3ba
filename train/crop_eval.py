"""Run a checkpoint over prepared real crops (`lidarcap data prepare`) and score it.

Real crops carry no SMPL translation, so the network input is always the crop's
points minus the centroid of its distinct points (`normalize: centroid`). A
checkpoint trained with ``normalize: trans`` saw points minus the SMPL `trans`
instead; with no `trans` here, the centroid stands in for it and the report says
so (`input_offset`): the centroid of the visible (sensor-facing) surface lies some
centimetres in front of the SMPL origin, a shift such a network never saw.

The predicted body (β = 0) has no translation either. It is placed in the crop's
frame in two ways, both reported:
- ``centroid``: its pelvis (joint 0) at the crop's point centroid;
- ``fitted``: from there, a translation-only ICP (each step moves the body by the
  mean of point − closest surface point) that minimises the point-to-surface
  distance, so the score judges the pose and not the unknown translation.

Scores, over the real (not end-padding) frames:
- every crop: mean / median distance from the observed points to the predicted
  body surface (exact point-to-triangle, `train.surface`), the share of points
  within `near_m` (5 cm) of the surface, and part coverage: the share of the 24
  body parts (each vertex belongs to the joint with its largest skinning weight)
  that hold at least one point within `near_m`. A single sensor sees one side of a
  person, so full coverage is not expected: compare checkpoints, not the absolute.
- crops with Waymo keypoints (`keypoints`, `keypoints_mask`, SMPL slots per
  `realdata.waymo.WAYMO_TO_SMPL`): MPJPE and PCK@0.3/0.5 over the mapped
  (frame, joint) pairs, both skeletons aligned on the mid-hip (mean of SMPL
  joints 1 and 2; Waymo's hips sit on those slots), frames with both hips only.

Outputs in `out`: metrics.json, metrics.md, overlays.png (points on the fitted
mesh, `SENSOR_VIEWS` front/side: looking along the sensor's +x and from its side,
which is the sensor's own view for a person straight ahead; the crop files do not
keep the bearing) and per_frame.npz.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from common.atomic import atomic_path, write_bytes, write_text
from common.errors import InputError
from common.figures import png_bytes
from common.version import package_version
from train.windows import DataConfig, WindowDataset, load_split
from train.metrics import M_TO_MM, mpjpe, pck
from train.surface import point_mesh_distance
from common.layout import SEQ_LEN, read_split, split_keys

HIPS = (1, 2)          # SMPL L_Hip, R_Hip: the mid-hip root of the keypoint metrics
NEAR_M = 0.05
ICP_STEPS = 8
PCK_THRESHOLDS = (0.3, 0.5)
KEYPOINT_KEYS = frozenset({"keypoints", "keypoints_mask"})


class CropWindows(WindowDataset):
    """Every 16-frame window of prepared crop files, labelled or not, centroid input.

    `WindowDataset` keeps labelled windows only (it serves training); crops of KITTI
    and Waymo have no SMPL labels, and inference needs no labels, so this keeps all
    windows and reuses its per-window input pipeline unchanged.
    """

    def __init__(self, paths: Sequence[str | Path], cfg: DataConfig, *, seed: int = 0):
        if not paths:
            raise InputError("data: no crop files given")
        self.cfg = dataclasses.replace(cfg, normalize="centroid")
        # Evaluation: no augmentation, no beam emulation.
        self.seed, self.train, self.epoch, self.augment, self.emulation = seed, False, 0, None, None
        self.splits = [load_split(p, need_distinct=True) for p in paths]
        self.windows = np.array([(si, start) for si, s in enumerate(self.splits)
                                 for start in range(0, len(s.pose), SEQ_LEN)], dtype=np.int64)


def keypoint_errors(pred_joints: np.ndarray, keypoints: np.ndarray, mask: np.ndarray) -> dict:
    """MPJPE (mm) and PCK of predicted joints (F, 24, 3) against keypoints at SMPL slots
    (F, 24, 3) with mask (F, 24), mid-hip aligned, over the masked (frame, joint) pairs
    of frames that have both hips."""
    mask = np.asarray(mask, bool)
    frames = mask[:, HIPS[0]] & mask[:, HIPS[1]]
    out = {"n_frames": int(frames.sum()), "n_pairs": 0, "mpjpe": None,
           **{f"pck_{t}": None for t in PCK_THRESHOLDS}}
    if not frames.any():
        return out
    mid = lambda j: j - j[:, list(HIPS)].mean(1, keepdims=True)  # noqa: E731
    p, g = mid(np.asarray(pred_joints)[frames]), mid(np.asarray(keypoints)[frames])
    m = mask[frames]
    # (frame, joint) pairs as one joint per row: the metrics average over rows.
    pp, gg = p[m][:, None, :], g[m][:, None, :]
    out["n_pairs"] = int(m.sum())
    out["mpjpe"] = mpjpe(pp, gg)
    for t in PCK_THRESHOLDS:
        out[f"pck_{t}"] = pck(pp, gg, t)
    return out


def fit_translation(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray,
                    steps: int = ICP_STEPS) -> tuple[np.ndarray, np.ndarray]:
    """Translation t (3,) moving the mesh onto the points (point-to-surface ICP) and the
    final distances (N,)."""
    t = np.zeros(3)
    for _ in range(steps):
        _, _, q = point_mesh_distance(points, vertices + t, faces)
        step = (points - q).mean(0)
        t = t + step
        if np.linalg.norm(step) < 1e-4:
            break
    d, _, _ = point_mesh_distance(points, vertices + t, faces)
    return t, d


def surface_scores(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray, vertex_part: np.ndarray,
                   near_m: float = NEAR_M, n_parts: int = 24) -> dict:
    """Label-free scores of one frame: distances (m), share near the surface, parts hit."""
    d, face, q = point_mesh_distance(points, vertices, faces)
    tri = faces[face]
    # A point belongs to the part of its nearest triangle corner.
    corner = np.argmin(np.linalg.norm(vertices[tri] - q[:, None], axis=-1), axis=1)
    parts = vertex_part[tri[np.arange(len(tri)), corner]]
    near = d < near_m
    return {"mean": float(d.mean()), "median": float(np.median(d)), "near": float(near.mean()),
            "parts": float(len(np.unique(parts[near])) / n_parts), "distances": d}


@dataclasses.dataclass
class CropEvalReport:
    metrics: dict
    table: str
    files: list[Path]


def markdown(report: dict) -> str:
    lines = ["| placement | point→surface mean (mm) | median (mm) | within 5 cm | parts covered |",
             "|---|---:|---:|---:|---:|"]
    for name in ("centroid", "fitted"):
        s = report["surface"][name]
        lines.append(f"| {name} | {s['mean_mm']:.1f} | {s['median_mm']:.1f} | {s['near']:.3f} | "
                     f"{s['parts']:.3f} |")
    text = "\n".join(lines) + "\n"
    kp = report.get("keypoints")
    if kp is not None:
        fmt = lambda v, f: "–" if v is None else format(v, f)  # noqa: E731
        text += ("\n| keypoints (mid-hip aligned) | frames | pairs | MPJPE (mm) | PCK@0.3 | PCK@0.5 |\n"
                 "|---|---:|---:|---:|---:|---:|\n"
                 f"| mapped Waymo joints | {kp['n_frames']} | {kp['n_pairs']} | {fmt(kp['mpjpe'], '.1f')} | "
                 f"{fmt(kp['pck_0.3'], '.3f')} | {fmt(kp['pck_0.5'], '.3f')} |\n")
    return text


def render_overlays(frames: list[dict], faces: np.ndarray, title: str) -> bytes:
    """PNG: one row per frame, front and side views from the sensor, mesh + points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from motions.render import SENSOR_VIEWS, draw_mesh, draw_points

    fig, axes = plt.subplots(len(frames), 2, figsize=(5.0, 2.6 * len(frames)), squeeze=False, dpi=110)
    for r, fr in enumerate(frames):
        for c, view in enumerate(("front", "side")):
            ax = axes[r, c]
            draw_mesh(ax, fr["vertices"], faces, view, views=SENSOR_VIEWS, alpha=0.8)
            draw_points(ax, fr["points"], view, views=SENSOR_VIEWS, size=5.0)
            ax.set_title(f"{fr['label']} {view}\n{fr['mean_mm']:.0f} mm, {fr['near']:.0%} < 5 cm", fontsize=7)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return png_bytes(fig)


def evaluate_crops(checkpoint: str | Path, data: Sequence[str | Path], out: str | Path, *,
                   body: str | None = None, device: str = "auto", batch_size: int = 16,
                   near_m: float = NEAR_M, overlays: int = 6, progress: bool = True) -> CropEvalReport:
    import torch
    from tqdm import tqdm

    from motions.body import load_body_model
    from train.checkpoint import model_from_checkpoint
    from train.device import resolve_device
    from train.predict import predict
    from train.rotations import rotmats_to_pose

    model, cfg = model_from_checkpoint(checkpoint, body=body)
    ds = CropWindows(list(data), cfg.data, seed=cfg.seed)
    rot = torch.cat([pred["rotmats"].double() for pred, _ in
                     predict(model, ds, batch_size, resolve_device(device), False, progress)])
    pose = rotmats_to_pose(rot).reshape(len(ds), SEQ_LEN, 72).numpy()
    bm = load_body_model(cfg.body)
    faces = np.asarray(bm.faces)
    vertex_part = np.argmax(np.asarray(bm.data.weights), axis=1)
    kp_data = {s.path: read_split(s.path, list(KEYPOINT_KEYS))
               if KEYPOINT_KEYS <= split_keys(s.path) else None
               for s in ds.splits}

    rows, per_frame, pred_j, kps, kmask, shown = [], [], [], [], [], []
    for w in tqdm(range(len(ds)), desc="score crops", unit="window", disable=not progress, leave=False):
        s, sl = ds.window_frames(w)
        po = bm.forward(pose[w])
        joints = po.joints if cfg.model.body_joints == "skeleton" else \
            np.einsum("jv,fvc->fjc", np.asarray(bm.data.J_regressor), po.vertices)
        kd = kp_data[s.path]
        for t, f in enumerate(range(sl.start, sl.stop)):
            if not s.valid[f]:
                continue
            pts = s.points[f][s.distinct[f]].astype(np.float64)
            placed = po.vertices[t] - joints[t, 0] + s.centroid[f]
            at_centroid = surface_scores(pts, placed, faces, vertex_part, near_m)
            shift, _ = fit_translation(pts, placed, faces)
            fitted = surface_scores(pts, placed + shift, faces, vertex_part, near_m)
            rows.append({"centroid": at_centroid, "fitted": fitted})
            per_frame.append((s.seq_id[f], s.frame_id[f], s.distance[f], len(pts), at_centroid["mean"],
                              fitted["mean"], fitted["near"], fitted["parts"], *shift))
            if kd is not None:
                pred_j.append(joints[t])
                kps.append(kd["keypoints"][f])
                kmask.append(kd["keypoints_mask"][f].astype(bool))
            if len(shown) < overlays:
                shown.append({"vertices": placed + shift, "points": pts, "mean_mm": fitted["mean"] * M_TO_MM,
                              "near": fitted["near"], "label": f"seq {s.seq_id[f]} f{s.frame_id[f]}"})
    if not rows:
        raise InputError(f"{[str(p) for p in data]}: no real (non-padding) frames to score")

    def agg(name: str) -> dict:
        r = [x[name] for x in rows]
        return {"mean_mm": float(np.mean([x["mean"] for x in r]) * M_TO_MM),
                "median_mm": float(np.median(np.concatenate([x["distances"] for x in r])) * M_TO_MM),
                "near": float(np.mean([x["near"] for x in r])),
                "parts": float(np.mean([x["parts"] for x in r]))}

    trained_on = cfg.data.normalize
    report = {
        "package_version": package_version(),
        "checkpoint": str(checkpoint), "data": [str(p) for p in data], "body": bm.name,
        "frames": len(rows), "windows": len(ds), "near_m": near_m, "trained_normalize": trained_on,
        "input_offset": "crop centroid" + ("" if trained_on == "centroid" else
                                           " (checkpoint trained with 'trans', which crops do not have)"),
        "placement": {"centroid": "pelvis at the crop centroid",
                      "fitted": f"translation-only point-to-surface ICP from the centroid, ≤ {ICP_STEPS} steps"},
        "surface": {"centroid": agg("centroid"), "fitted": agg("fitted")},
        "surface_note": "means over frames of the per-frame mean distance; median over all points; "
                        "parts: share of the 24 skinning parts with a point within near_m",
        "keypoints": keypoint_errors(np.stack(pred_j), np.stack(kps), np.stack(kmask)) if pred_j else None,
    }
    out = Path(out)
    table = markdown(report)
    files = [out / "metrics.json", out / "metrics.md", out / "overlays.png", out / "per_frame.npz"]
    write_text(files[0], json.dumps(report, indent=2) + "\n")
    write_text(files[1], f"# Crops: {Path(checkpoint).name} on {', '.join(Path(p).name for p in data)}\n\n"
                         f"{table}\n{len(rows)} frames; input: {report['input_offset']}.\n")
    write_bytes(files[2], render_overlays(shown, faces, f"{Path(checkpoint).name}: points (red) on the "
                                                        f"fitted predicted body"))
    cols = np.array(per_frame, dtype=np.float64)
    with atomic_path(files[3]) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, seq_id=cols[:, 0], frame_id=cols[:, 1], distance=cols[:, 2],
                                num_points=cols[:, 3], mean_dist_centroid=cols[:, 4], mean_dist_fitted=cols[:, 5],
                                near_fitted=cols[:, 6], parts_fitted=cols[:, 7], shift=cols[:, 8:11],
                                pred_pose=pose.reshape(-1, 72))
    return CropEvalReport(metrics=report, table=table, files=files)
