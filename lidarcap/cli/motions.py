"""`lidarcap motions list | preview | convert`: the motion library and clip files."""

from __future__ import annotations

import argparse
import io
from pathlib import Path

from common.errors import InputError


def register(subparsers) -> None:
    from lidarcap.cli.motions_check import motions_subparsers

    sub = motions_subparsers(subparsers)
    p = sub.add_parser("list", help="list the motion kinds of the built-in library",
                       description="List the procedural motion kinds and the shipped CMU clips (cmu:<name>).")
    p.set_defaults(func=_list)

    p = sub.add_parser("preview", help="render a kind or a clip file to a PNG strip or a GIF",
                       description="Render a library kind or a clip file (BVH, AMASS .npz, saved clip) on "
                                   "a body: a PNG strip of frames (front and side views) or an animated GIF.")
    p.add_argument("clip", metavar="KIND|FILE", help="a library kind (see `lidarcap motions list`) or a clip file")
    p.add_argument("--out", type=Path, required=True, help="output .png (strip of frames) or .gif (animation)")
    _clip_options(p)
    p.add_argument("--frames", type=int, default=8, help="frames in a PNG strip (default 8)")
    p.add_argument("--gif-fps", type=float, default=10.0, help="frame rate of a GIF (default 10)")
    p.set_defaults(func=_preview)

    p = sub.add_parser("convert", help="convert a BVH or AMASS file to a saved clip (.npz)",
                       description="Read a BVH (retargeted to SMPL-24) or AMASS .npz (Y up, grounded on the "
                                   "body) and save it as the project's own clip .npz.")
    p.add_argument("input", type=Path, metavar="IN", help="BVH, AMASS .npz or saved clip")
    p.add_argument("--out", type=Path, required=True, help="output clip .npz")
    p.add_argument("--fps", type=float, help="resample to this frame rate")
    p.add_argument("--joint-map", type=Path, help="joint-map YAML for a non-CMU BVH skeleton "
                                                  "(schema: motions/bvh.py; examples: configs/joint_maps/)")
    p.add_argument("--body", default="free", help="'free' or an SMPL-format .pkl/.npz to retarget and ground on")
    p.set_defaults(func=_convert)


def _clip_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=4.0, help="length of a generated clip (default 4)")
    p.add_argument("--fps", type=float, help="frame rate (default 30 for a kind; a file keeps its own)")
    p.add_argument("--seed", type=int, default=0, help="seed of a generated clip (default 0)")
    p.add_argument("--body", default="free", help="'free' or an SMPL-format .pkl/.npz (default: free)")
    p.add_argument("--speed", type=float, help="style of a generated clip: tempo factor (1 = natural)")
    p.add_argument("--amplitude", type=float, help="style: size of the motion (1 = typical)")
    p.add_argument("--handedness", choices=("right", "left"), help="style: gesturing hand (default from the seed)")
    p.add_argument("--turning", type=float, help="style: degrees per second of turning (walking, jogging, "
                                                  "running, turning_around)")
    p.add_argument("--heading", type=float, help="style: initial facing in degrees about +Y")


STYLE_FLAGS = ("speed", "amplitude", "handedness", "turning", "heading")


def _list(args: argparse.Namespace) -> int:
    from motions.library import list_kinds

    for kind in list_kinds():
        print(kind)
    return 0


def clip_from_arg(args: argparse.Namespace, body, style: dict | None = None):
    """The clip named by `args.clip`: a clip file (resampled to `--fps` if given) or a
    library kind generated on `body` with `--seconds`, `--fps` (default 30), `--seed`."""
    if args.fps is not None and not args.fps > 0:
        raise InputError(f"--fps: expected a positive number, got {args.fps}")
    path = Path(args.clip)
    if path.is_file():
        from motions.clips import load_clip
        return load_clip(path, fps=args.fps, body=body)
    from motions.library import canonical_kind, list_kinds, make_clip
    try:
        canonical_kind(args.clip)
    except InputError:
        raise InputError(f"{args.clip}: neither a clip file nor a library kind; "
                         f"kinds: {', '.join(list_kinds())}") from None
    return make_clip(args.clip, seconds=args.seconds, fps=args.fps or 30.0, seed=args.seed, body=body,
                     **(style or {}))


def _style(args: argparse.Namespace) -> dict:
    return {k: getattr(args, k) for k in STYLE_FLAGS if getattr(args, k) is not None}


def _preview(args: argparse.Namespace) -> int:
    import numpy as np

    from motions.body import load_body_model
    from motions.clips import posed_vertices
    from motions.render import render_body_views

    suffix = args.out.suffix.lower()
    if suffix not in (".png", ".gif"):
        raise InputError(f"--out {args.out}: expected a .png (strip) or .gif (animation)")
    if args.frames < 1 or not args.gif_fps > 0:
        raise InputError("--frames must be ≥ 1 and --gif-fps positive")
    body = load_body_model(args.body)
    clip = clip_from_arg(args, body, _style(args))
    title = f"{clip.kind or Path(args.clip).name}: {clip.num_frames} frames at {clip.fps:g} fps"
    if suffix == ".png":
        idx = np.unique(np.linspace(0, clip.num_frames - 1, args.frames).round().astype(int))
        out = body.forward(clip.pose[idx], clip.betas, clip.trans[idx])
        render_body_views(out.vertices, body.faces, args.out, title=title)
    else:
        step = max(1, int(round(clip.fps / args.gif_fps)))
        frames = clip.replace(pose=clip.pose[::step], trans=clip.trans[::step])
        verts = np.concatenate(list(posed_vertices(body, frames)))
        _write_gif(verts, body.faces, args.out, 1000.0 * step / clip.fps, title)
    print(args.out)
    return 0


def _write_gif(vertices, faces, path: Path, frame_ms: float, title: str) -> None:
    """Front and side views per frame, in one fixed world window so travel shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from common.atomic import atomic_path
    from motions.render import draw_mesh, project

    views = ("front", "side")
    limits = []
    for view in views:
        xy, _ = project(vertices.reshape(-1, 3), view)
        lo, hi = xy.min(0) - 0.1, xy.max(0) + 0.1
        limits.append((lo, hi))
    images = []
    for k, verts in enumerate(vertices):
        fig, axes = plt.subplots(1, 2, figsize=(6, 4), squeeze=False)
        for ax, view, (lo, hi) in zip(axes[0], views, limits):
            draw_mesh(ax, verts, faces, view)
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(view, fontsize=8)
        fig.suptitle(f"{title}  [{k + 1}/{len(vertices)}]", fontsize=8)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=70)
        plt.close(fig)
        buf.seek(0)
        images.append(Image.open(buf).convert("P", palette=Image.ADAPTIVE))
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(round(frame_ms)), loop=0)


def _convert(args: argparse.Namespace) -> int:
    from motions.clips import load_clip

    if args.fps is not None and not args.fps > 0:
        raise InputError(f"--fps: expected a positive number, got {args.fps}")
    clip = load_clip(args.input, fps=args.fps, joint_map=args.joint_map, body=args.body)
    clip.save(args.out)
    print(f"{args.out}: {clip.num_frames} frames at {clip.fps:g} fps ({clip.duration:.2f} s), kind {clip.kind!r}")
    return 0
