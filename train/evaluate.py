"""Evaluate a checkpoint on split files with the official protocol (lidarcap.md §5).

Predicted rotation matrices → axis-angle poses; `train.metrics.evaluate_poses`
poses both prediction and ground truth with β = 0 and no translation,
root-aligns and scores them. Outputs in `out`:

- metrics.json: every metric, overall and per distance bin, plus run details;
- metrics.md: a table with the columns of the paper's Table 1;
- per_distance.png: MPJPE / PA-MPJPE per distance bin (padding left out) with frame
  counts;
- predictions.npz: `pred_rotmats` (W, 16, 24, 3, 3) float64 as the official
  released predictions, and `pred_pose` / `gt_pose` (F, 72).

The checkpoint may be ours or an official LiDARCap file (`train.official`). The
"unpadded" MPJPE with regressed joints is the number training logs as `val_mpjpe_mm`
for a model with `body_joints: regressed` (the default) on the same file: both are
J_regressor joints at β = 0, root-aligned, over the frames that are not end padding.
metrics.json names the joints scored here and those the model was trained on.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from common.atomic import atomic_path, write_bytes, write_text
from common.config import to_dict
from common.figures import png_bytes
from common.version import package_version

# Paper Table 1 column order and headers.
TABLE_COLUMNS = (("mpjpe", "MPJPE (mm)"), ("pa_mpjpe", "PA-MPJPE (mm)"), ("pck_0.5", "PCK@0.5"),
                 ("pck_0.3", "PCK@0.3"), ("accel", "Accel (mm/f²)"), ("pve", "PVE (mm)"))


@dataclasses.dataclass
class EvalReport:
    metrics: dict
    table: str
    files: list[Path]


def markdown_table(rows: Sequence[tuple[str, dict]]) -> str:
    """Rows of (label, metrics) as a markdown table in the paper's column order."""
    head = "| Method | " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
    sep = "|---|" + "|".join("---:" for _ in TABLE_COLUMNS) + "|"
    lines = [head, sep]
    for label, m in rows:
        cells = []
        for key, _ in TABLE_COLUMNS:
            v = m.get(key)
            if v is None or (isinstance(v, float) and not np.isfinite(v)):
                cells.append("–")
            elif key.startswith("pck"):
                cells.append(f"{v:.3f}")
            else:
                cells.append(f"{v:.2f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_per_distance(bins: list[dict], title: str) -> bytes:
    """PNG bytes: MPJPE and PA-MPJPE per distance bin, frame counts on top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [b["label"] for b in bins]
    x = np.arange(len(bins))
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    w = 0.38
    mp = [b["mpjpe"] for b in bins]
    pa = [b["pa_mpjpe"] for b in bins]
    ax.bar(x - w / 2, mp, w, label="MPJPE")
    ax.bar(x + w / 2, pa, w, label="PA-MPJPE")
    for xi, b, top in zip(x, bins, np.fmax(mp, pa)):
        ax.annotate(f"n={b['n_frames']}", (xi, top), ha="center", va="bottom", fontsize=8,
                    xytext=(0, 2), textcoords="offset points")
    ax.set_xticks(x, labels)
    ax.set_xlabel("distance to the sensor (m)")
    ax.set_ylabel("error (mm)")
    ax.set_title(title)
    ax.set_ylim(0, 1.2 * float(np.nanmax(np.fmax(mp, pa))))   # room for the counts and legend
    ax.legend(loc="upper left", ncol=2)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return png_bytes(fig)


def collect_poses(model, ds, batch_size: int, device, amp: bool = False,
                  progress: bool = True) -> dict[str, np.ndarray]:
    """Over the frames of the windows of `ds`, in order: predicted `rotmats` (W, T, 24, 3, 3)
    and `pose` (F, 72), ground truth `gt_pose` (F, 72), all in the data's axes, and
    `valid`, `distance` (F,)."""
    import torch

    from train.predict import predict
    from train.rotations import rotmats_to_pose

    rot, gt_pose, valid, dist = [], [], [], []
    for pred, batch in predict(model, ds, batch_size, device, amp, progress):
        rot.append(pred["rotmats"].double())
        gt_pose.append(batch["pose"].double())
        valid.append(batch["valid"])
        dist.append(batch["distance"].double())
    rotmats = torch.cat(rot)
    return {"rotmats": rotmats.numpy(), "pose": rotmats_to_pose(rotmats).reshape(-1, 72).numpy(),
            "gt_pose": torch.cat(gt_pose).reshape(-1, 72).numpy(),
            "valid": torch.cat(valid).reshape(-1).numpy(), "distance": torch.cat(dist).reshape(-1).numpy()}


def _mpjpe_note(joints: str, trained: str) -> str:
    same = "the same definition as" if joints == trained else "NOT the definition of"
    return (f"MPJPE here: {joints} joints at beta = 0, root-aligned; 'unpadded' is {same} the training "
            f"log's val_mpjpe_mm ({trained} joints of the model against full_joints, padding left out)")


def evaluate_checkpoint(checkpoint: str | Path, data: Sequence[str | Path], out: str | Path, *,
                        normalize: str | None = None, body: str | None = None, device: str = "auto",
                        batch_size: int = 16, amp: bool = False, progress: bool = True,
                        joints: str = "regressed") -> EvalReport:
    """`joints`: 'regressed' (J_regressor @ posed vertices, the official protocol) or
    'skeleton' (the body's posed skeleton joints, for models trained with body_joints: skeleton)."""
    from motions.body import load_body_model
    from train.windows import WindowDataset
    from train.checkpoint import load_checkpoint, model_from_loaded
    from train.device import resolve_device
    from train.metrics import evaluate_poses

    ckpt = load_checkpoint(checkpoint)
    model, cfg = model_from_loaded(ckpt, checkpoint, body)
    data_cfg = cfg.data if normalize is None else dataclasses.replace(cfg.data, normalize=normalize)
    ds = WindowDataset(list(data), data_cfg, seed=cfg.seed, train=False)
    got = collect_poses(model, ds, batch_size, resolve_device(device), amp, progress)
    pred_pose, gt, valid_np, dist_np = got["pose"], got["gt_pose"], got["valid"], got["distance"]
    metrics_body = load_body_model(body if body is not None else cfg.body)
    # The official numbers include the end-padding frames (lidarcap.md §1.4); the
    # second set leaves them out, so repeated frames do not flatter the accel error.
    has_dist = bool(np.all(np.isfinite(dist_np)))
    official = evaluate_poses(pred_pose, gt, metrics_body, distances=dist_np if has_dist else None,
                              joints=joints)
    unpadded = evaluate_poses(pred_pose[valid_np], gt[valid_np], metrics_body,
                              distances=dist_np[valid_np] if has_dist else None, joints=joints)

    out = Path(out)
    label = f"LiDARCap ({Path(checkpoint).name}, input − {data_cfg.normalize})"
    report = {
        "package_version": package_version(),
        "checkpoint": str(checkpoint), "checkpoint_format": ckpt["format"],
        "checkpoint_package_version": ckpt.get("package_version"),
        "data": [str(p) for p in data], "normalize": data_cfg.normalize,
        "body": metrics_body.name, "joints": joints, "trained_joints": cfg.model.body_joints,
        "mpjpe_note": _mpjpe_note(joints, cfg.model.body_joints),
        "windows": len(ds), "frames": int(len(gt)),
        "padded_frames": int((~valid_np).sum()), "official": official, "unpadded": unpadded,
        "config": to_dict(cfg),
    }
    table = markdown_table([(label, official), ("  without padded frames", unpadded)])
    files = [out / "metrics.json", out / "metrics.md", out / "per_distance.png", out / "predictions.npz"]
    write_text(files[0], json.dumps(report, indent=2) + "\n")
    notes = (f"{len(gt)} frames ({int((~valid_np).sum())} of them end padding) in {len(ds)} windows of "
             f"{', '.join(str(p) for p in data)}; body '{metrics_body.name}', β = 0, {joints} joints, "
             f"root-aligned.")
    write_text(files[1], f"# {label}\n\n{table}\n{notes}\n")
    bins = [b for b in unpadded.get("bins", []) if b["n_frames"] > 0]
    write_bytes(files[2], plot_per_distance(bins, label) if bins else plot_per_distance(
        [{"label": "all", **unpadded}], label + " (no distances in the data)"))
    with atomic_path(files[3]) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, pred_rotmats=got["rotmats"], pred_pose=pred_pose, gt_pose=gt,
                                valid=valid_np, distance=dist_np)
    return EvalReport(metrics=report, table=table, files=files)
