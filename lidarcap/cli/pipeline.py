"""`lidarcap run`, `lidarcap study ...`, `lidarcap export`."""

from __future__ import annotations

import argparse

from common.config import parse_overrides


def _run(args: argparse.Namespace) -> int:
    from lidarcap.pipeline import load_pipeline_config, run_pipeline

    cfg = load_pipeline_config(args.config, parse_overrides(args.set))
    path = run_pipeline(cfg)
    print(f"report: {path}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from lidarcap.studies import run_study

    path = run_study(args.kind, args.config, parse_overrides(args.set))
    print(f"report: {path}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from lidarcap.export import export_ply, export_rerun, load_frames, parse_frames
    from motions.body import load_body_model

    selected = parse_frames(args.frames)
    body = load_body_model(args.body)
    frames = load_frames(args.data, args.predictions, selected, body)
    written = export_ply(frames, body.faces, args.out)
    print(f"{len(written)} PLY files under {args.out}")
    if args.rerun:
        print(f"rerun recording: {export_rerun(frames, body.faces, args.rerun)}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    from lidarcap.studies import STUDIES

    p = sub.add_parser("run", help="the main job: simulate, pretrain, fine-tune, evaluate, report",
                       description="Run a pipeline config; finished stages are cached and skipped.")
    p.add_argument("--config", required=True, help="configs/pipeline/<name>.yaml")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config key")
    p.set_defaults(func=_run)

    s = sub.add_parser("study", help="sensor, distance, label-fraction and ablation studies",
                       description="Run one of the paper-style studies from a study config.")
    s.add_argument("kind", choices=sorted(STUDIES))
    s.add_argument("--config", required=True, help="configs/study/<kind>.yaml")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    s.set_defaults(func=_study)

    e = sub.add_parser("export", help="scans and bodies to PLY sequences (and a Rerun .rrd)",
                       description="Write scan points, ground-truth and predicted meshes per frame.")
    e.add_argument("--data", required=True, help="a split file (HDF5 layout)")
    e.add_argument("--predictions", help="predictions.npz from `lidarcap evaluate`")
    e.add_argument("--out", required=True, help="output folder (scan/, gt/, pred/)")
    e.add_argument("--frames", default="0:32", help="frame range START:STOP (default 0:32)")
    e.add_argument("--body", default="free")
    e.add_argument("--rerun", help="also write a Rerun recording here (.rrd)")
    e.set_defaults(func=_export)
