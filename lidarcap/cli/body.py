"""`lidarcap body ...`: bake the free body, preview poses."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from common.errors import InputError


def read_pose_file(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses (T, 72) and optional betas from .npy, .npz ('pose'/'poses', 'betas'), .json or .txt."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: pose file not found")
    betas = None
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            pose = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                key = next((k for k in ("pose", "poses") if k in z.files), None)
                if key is None:
                    raise InputError(f"{path}: no 'pose' or 'poses' array; found {z.files}")
                pose = z[key]
                betas = z["betas"] if "betas" in z.files else None
        elif suffix == ".json":
            obj = json.loads(path.read_text())
            if not isinstance(obj, dict) or "pose" not in obj:
                raise InputError(f"{path}: expected a JSON object with a 'pose' list (72 numbers)")
            pose = np.asarray(obj["pose"], dtype=float)
            b = obj.get("beta", obj.get("betas"))
            betas = None if b is None else np.asarray(b, dtype=float)
        elif suffix == ".txt":
            pose = np.loadtxt(path, ndmin=2)
        else:
            raise InputError(f"{path}: unknown pose file type '{suffix}'; expected .npy, .npz, .json or .txt")
    except (ValueError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: could not read poses ({exc})") from None
    pose = np.asarray(pose, dtype=float)
    if pose.ndim == 1:
        pose = pose[None]
    if pose.ndim != 2 or pose.shape[1] not in (72, 156, 165):
        raise InputError(f"{path}: field 'pose': expected shape (72,) or (T, 72), got {pose.shape}")
    return pose[:, :72], betas


def _preview(args: argparse.Namespace) -> int:
    from motions.body import load_body_model
    from motions.render import render_body_views

    body = load_body_model(args.body)
    pose, betas = read_pose_file(args.pose)
    if len(pose) > args.max_frames:
        pose = pose[np.linspace(0, len(pose) - 1, args.max_frames).round().astype(int)]
    out = body.forward(pose, betas if betas is None or betas.ndim == 1 else betas[: len(pose)])
    path = render_body_views(out.vertices, body.faces, args.out, title=f"{Path(args.pose).name} on {body.name}",
                             joints=out.joints, parents=body.parents)
    print(path)
    return 0


def _bake(args: argparse.Namespace) -> int:
    from motions.bake import bake_free_body

    path = bake_free_body(args.out, seed=args.seed, n_samples=args.samples)
    print(path)
    return 0


def _info(args: argparse.Namespace) -> int:
    from motions.body import load_body_model

    body = load_body_model(args.body)
    rest = body.forward(np.zeros(72)).vertices[0]
    print(f"body: {body.name}\nvertices: {body.num_vertices}\nfaces: {len(body.faces)}\n"
          f"betas: {body.num_betas}\nheight (T-pose, beta=0): {np.ptp(rest[:, 1]):.3f} m")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("body", help="body models: bake the free body, preview poses",
                       description="Body models: SMPL-format files and the shipped free body.")
    verbs = p.add_subparsers(dest="body_verb", metavar="VERB")
    verbs.required = True

    pv = verbs.add_parser("preview", help="render front and side views of poses to a PNG",
                          description="Render poses (.npy/.npz/.json/.txt, (72,) or (T,72)) on a body.")
    pv.add_argument("--pose", required=True, help="pose file")
    pv.add_argument("--out", required=True, help="output PNG")
    pv.add_argument("--body", default="free", help="'free' or the path of an SMPL .pkl/.npz (default: free)")
    pv.add_argument("--max-frames", type=int, default=8, help="at most this many frames in the strip")
    pv.set_defaults(func=_preview)

    pb = verbs.add_parser("bake", help="bake the free anny body into the SMPL file format",
                          description="Re-create motions/assets/free_body.npz from the anny package "
                                      "(needs `pip install lidarcap-synth[bake]`).")
    pb.add_argument("--out", default=str(Path(__file__).resolve().parent / "assets" / "free_body.npz"))
    pb.add_argument("--seed", type=int, default=0)
    pb.add_argument("--samples", type=int, default=1000, help="phenotype samples for the shape PCA")
    pb.set_defaults(func=_bake)

    pi = verbs.add_parser("info", help="print a body model's size and height")
    pi.add_argument("--body", default="free")
    pi.set_defaults(func=_info)
