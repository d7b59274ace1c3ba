"""Assembling a dataset from finished chunks: the split files, the release layout and the
summary, from one run's chunks (assemble) or from those of all shards (merge)."""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.atomic import locked, staged, write_text
from common.errors import InputError
from common import layout
from common.version import package_version
from simulate.chunks import chunk_path, load_chunk
from simulate.config import (SPLITS, SimulateConfig, config_text, load_simulate_config, plan_sequences,
                             sensor_label)
from simulate.outdir import CONFIG_NAME, check_empty, finish, record_run, shard_manifest


def _pad(result: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, layout.Ragged]]:
    """One sequence padded to whole T = 16 windows by repeating its last frame (the official dump's rule)."""
    n = len(result["frames"]["pose"])
    idx = layout.pad_to_windows(n)
    frames = {k: v[idx] for k, v in result["frames"].items()}
    frames["is_pad"] = np.arange(len(idx)) >= n
    ragged = {k: rows.take(idx) for k, rows in result["ragged"].items()}
    return frames, ragged


@dataclass
class _Candidates:
    """The frames a summary scan may show (those with points) of one sequence: all that is
    kept of it for the pick, so that only the picked sequences are read again."""
    split: str
    index: int
    frames: np.ndarray      # frame indices within the sequence
    distance: np.ndarray    # their distances


def assemble(cfg: SimulateConfig, chunks: dict[int, Path], out: Path) -> dict:
    """Write the split files, the release layout and the summary from finished chunks.

    One sequence at a time: its chunk is read, appended to the split file and written
    out in the release layout before the next is read, so memory holds one sequence.
    """
    from simulate import release, summary as summ

    plans = plan_sequences(cfg)
    stats, plot_data, candidates, release_splits = {}, {}, [], {}
    edges = list(cfg.scene.placement.table_edges)
    for split in SPLITS:
        metas, names, counts, dist = [], [], [], []
        sensors: list[dict] = []   # the split's distinct sensor records (a mixture's), by sensor_id
        with contextlib.ExitStack() as stack:
            writer = None
            for plan in (p for p in plans if p.split == split):
                r = load_chunk(chunks[plan.index], plan)
                metas.append(r["meta"])
                sizes = r["ragged"]["raw_points"].lengths().astype(int)
                counts.append(sizes)
                dist.append(r["frames"]["distance"])
                if not len(r["frames"]["pose"]):
                    continue
                names.append(plan.name)
                seen = np.flatnonzero(sizes)
                candidates.append(_Candidates(split, plan.index, seen, r["frames"]["distance"][seen]))
                if cfg.output.hdf5:
                    if writer is None:   # a split without frames gets no file
                        writer = stack.enter_context(layout.SplitWriter(out / f"lidarcap_{split}.hdf5", {
                            "generator": "lidarcap-synth simulate", "version": package_version(),
                            "config": config_text(cfg),
                            "sensor": sensor_label(cfg), "full_joints": cfg.full_joints}))
                    frames, ragged = _pad(r)
                    if "sensor" in r["meta"]:
                        if r["meta"]["sensor"] not in sensors:
                            sensors.append(r["meta"]["sensor"])
                        frames["sensor_id"] = np.full(len(frames["pose"]), sensors.index(r["meta"]["sensor"]))
                    writer.append(frames, ragged if cfg.output.raw else None)
                if cfg.output.release:
                    f = r["frames"]
                    release.write_sequence(out, plan.name, f["frame_id"], r["ragged"]["raw_points"],
                                           f["pose"], f["shape"], f["trans"], cfg.output.ply_format == "binary")
            if writer is not None:
                writer.attrs["sequences"] = json.dumps(metas, sort_keys=True)
                if sensors:
                    writer.attrs[layout.SENSORS_ATTR] = json.dumps(sensors, sort_keys=True)
        if cfg.output.release:
            release.write_split_list(out, split, names)
            release_splits[split] = names
        counts = np.concatenate(counts or [[]]).astype(int)
        dist = np.concatenate(dist or [[]])
        stats[split] = summ.split_stats(counts, dist, edges)
        stats[split]["sequences"] = len(metas)
        stats[split]["sequences_without_frames"] = len(metas) - len(names)
        stats[split]["empty_frames_seen"] = int(sum(m["empty"] for m in metas))
        plot_data[split] = (counts, dist)
    if cfg.output.release:
        release.write_info(out, package_version(), release_splits)
    result = {"generator": "lidarcap-synth simulate", "version": package_version(), "sensor": sensor_label(cfg),
              "fps": cfg.fps, "empty_frames": cfg.empty_frames, "splits": stats}
    if cfg.output.summary:
        write_text(out / "summary.json", json.dumps(result, indent=1, sort_keys=True))
        summ.plot_points(plot_data, edges, out / "summary_points.png")
        if cfg.output.summary_scans:
            summ.plot_scans(_scan_examples(cfg, chunks, candidates, cfg.output.summary_scans),
                            out / "summary_scans.png")
    return result


def _scan_examples(cfg: SimulateConfig, chunks: dict[int, Path], candidates: list[_Candidates],
                   count: int) -> list[dict]:
    """A few frames spread over the distance range, with their labelled meshes."""
    from motions.body import load_body_model
    from simulate.scene import Mount

    if not any(len(c.frames) for c in candidates):
        return []
    owner = np.repeat(np.arange(len(candidates)), [len(c.frames) for c in candidates])
    frame = np.concatenate([c.frames for c in candidates])
    order = np.argsort(np.concatenate([c.distance for c in candidates]), kind="stable")
    picks = order[np.linspace(0, len(order) - 1, min(count, len(order))).round().astype(int)]
    body = load_body_model(cfg.body)
    plans = plan_sequences(cfg)
    out: list[dict | None] = [None] * len(picks)
    # Each picked sequence is read once, in sequence order.
    for c in sorted(set(owner[picks].tolist())):
        index = candidates[c].index
        r = load_chunk(chunks[index], plans[index])
        f, split = r["frames"], candidates[c].split
        for slot in np.flatnonzero(owner[picks] == c):
            i = int(frame[picks[slot]])
            verts = body.forward(f["pose"][i], f["shape"][i], f["trans"][i]).vertices[0]
            R, _ = Mount(float(f["sensor_height"][i]), r["meta"]["tilt_deg"],
                         r["meta"].get("sensor", {}).get("roll_deg", 0.0)).site_to_sensor()
            pts = r["ragged"]["raw_points"][i]
            out[slot] = {"points": pts, "vertices": verts, "up": R @ [0.0, 0.0, 1.0],
                         "title": f"{split} seq {r['meta']['name']} frame {int(f['frame_id'][i]) + 1}\n"
                                  f"{f['distance'][i]:.1f} m, {len(pts)} points"}
    return out


def merge(shard_dirs: list[str | Path], out: str | Path) -> dict:
    """Assemble the chunks of shards 0..N-1 of one simulation into the dataset one run would give.

    `out` is locked while it is written, and holds nothing unless the merge succeeds.
    """
    dirs = [Path(d) for d in shard_dirs]
    manifests = [shard_manifest(d) for d in dirs]
    digests = {m["digest"] for m in manifests}
    if len(digests) != 1:
        raise InputError(f"shards {[str(d) for d in dirs]} come from different configs or inputs")
    counts = {m["shard"][1] for m in manifests}
    got = sorted(m["shard"][0] for m in manifests)
    if len(counts) != 1 or got != list(range(next(iter(counts)))):
        raise InputError(f"shards: expected each of 0/N .. N-1/N exactly once, got "
                         f"{sorted(tuple(m['shard']) for m in manifests)}")
    cfg = load_simulate_config(dirs[0] / CONFIG_NAME)
    out = Path(out)
    check_empty(out)
    owner = {i: d for d, m in zip(dirs, manifests) for i in m["sequences"]}
    chunks = {}
    for plan in plan_sequences(cfg):
        path = chunk_path(owner.get(plan.index, dirs[0]), plan.index)
        if plan.index not in owner or not path.is_file():
            raise InputError(f"{path}: missing chunk of sequence {plan.name}")
        chunks[plan.index] = path
    digest = digests.pop()
    with locked(out):
        check_empty(out)
        with staged(out, "merge") as stage:
            record_run(stage, cfg, digest, (0, 1))
            summary = assemble(cfg, chunks, stage)
        finish(cfg, out, digest, [])
    return summary

