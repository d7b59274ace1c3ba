"""End-to-end dataset generation speed: OS1-128 1024x10, the free body walking at 12-28 m.

Figures, all measured in this run:
- sequence: frames/s of `simulate.sequence.simulate_sequence` in one process (sampling the
  clip at the firing windows, batched skinning, BVH refit, culled cast, noise, crop,
  labels, 512-point fix), with a breakdown by stage; the motion clip is made once
  beforehand and read from a file, so clip synthesis is not counted;
- generate: frames/s of a whole `generate` run (32 sequences) with 1 and with 2 worker processes
  (process start, chunk files, HDF5, release layout and summary included), `--repeats`
  times each, alternating; the summary line takes each count's fastest run, as timeit
  does, and also gives the medians: on a shared VM the same code's speed varies by a
  third from one run to the next (other tenants), which the fastest run is least
  affected by. Each run also gives the CPU
  seconds of the parent (checks, assembly) and of the workers: CPU ms per frame that grow
  with the second worker mean the cores are slower together (shared caches, SMT siblings,
  other load), not that the run waits; the load average before each run is printed
  (every figure with one BLAS thread per process, as `generate` runs);
- baseline: the same frames done plainly: `body.forward` at sweep start and end,
  every ray of the frame cast (`cull=False`), same noise and crop;
- memory: peak RSS growth (and tracemalloc's peak) of `assemble` writing the split
  file of a multi-sequence dataset from its chunk files, streamed (one sequence at a
  time, as the simulator does), against the earlier in-memory way (every chunk of the
  split loaded, padded and concatenated, then written at once), each in a fresh
  process; the two files are checked to hold the same values. Its time gives the
  driver-side assembly rate (`assemble frames_per_s`), the ceiling of a cluster run
  that gathers into one file per split (docs/scaling.md).
The last line is `frames_per_s=<x> speedup_vs_plain=<y>` (x: the sequence figure).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def _config(clip_path: Path, sequences: int, frames: int, **extra):
    from common.config import from_dict
    from simulate.config import SimulateConfig

    data = {"seed": 0, "sensor": "ouster-os1-128", "motions": {"kinds": [], "clips": [str(clip_path)]},
            "train": {"sequences": sequences, "frames": frames}, "test": {"sequences": 0},
            "scene": {"placement": {"distance": "uniform", "range": [12.0, 28.0]}},
            "output": {"release": False, "summary": False}}
    data.update(extra)
    return from_dict(SimulateConfig, data)


def make_walk(path: Path, seconds: float) -> Path:
    from motions.library import make_clip

    make_clip("walking", seconds, 30.0, 0, turning=25.0).save(path)
    return path


class _Timers:
    """Wraps functions to add up their wall time."""

    def __init__(self):
        self.total = defaultdict(float)
        self._undo = []

    def wrap(self, owner, name: str, label: str) -> None:
        fn = getattr(owner, name)

        def timed(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.total[label] += time.perf_counter() - t0
        setattr(owner, name, timed)
        self._undo.append((owner, name, fn))

    def restore(self) -> None:
        for owner, name, fn in reversed(self._undo):
            setattr(owner, name, fn)


def bench_sequence(cfg, repeat: int) -> dict:
    from simulate import sequence
    from simulate.config import plan_sequences
    from simulate.scan import Scanner
    from simulate.skinning import FixedShapeSkinner

    ctx = sequence.Context(cfg)
    plans = plan_sequences(cfg)
    sequence.simulate_sequence(ctx, plans[0])                      # warm: clip file, skinner, Embree
    timers = _Timers()
    timers.wrap(Scanner, "scan", "scan (refit + culled cast + noise)")
    timers.wrap(FixedShapeSkinner, "vertices", "skinning")
    timers.wrap(FixedShapeSkinner, "lowest", "grounding")
    timers.wrap(FixedShapeSkinner, "transforms", "joint transforms")
    timers.wrap(FixedShapeSkinner, "rotate", "joint transforms")
    timers.wrap(sequence, "_firing_windows", "firing windows")
    timers.wrap(sequence, "crop_person", "crop")
    frames, points = 0, []
    t0 = time.perf_counter()
    try:
        for _ in range(repeat):
            for plan in plans:
                r = sequence.simulate_sequence(ctx, plan)
                frames += r["meta"]["frames"]
                points += [len(p) for p in r["ragged"]["raw_points"]]
    finally:
        timers.restore()
    wall = time.perf_counter() - t0
    parts = {k: round(v / frames * 1e3, 4) for k, v in timers.total.items()}
    parts["other"] = round(wall / frames * 1e3 - sum(parts.values()), 4)
    return {"frames": frames, "seconds": round(wall, 3), "frames_per_s": frames / wall,
            "ms_per_frame": parts, "mean_points": float(np.mean(points)) if points else 0.0}


def bench_generate(cfg, workers: int) -> dict:
    import resource

    from simulate.run import generate

    def cpu(who: int) -> float:
        r = resource.getrusage(who)
        return r.ru_utime + r.ru_stime

    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        c0, k0, t0 = cpu(resource.RUSAGE_SELF), cpu(resource.RUSAGE_CHILDREN), time.perf_counter()
        summary = generate(cfg, Path(tmp) / "out", workers=workers, progress=False)
        wall = time.perf_counter() - t0
        parent, children = cpu(resource.RUSAGE_SELF) - c0, cpu(resource.RUSAGE_CHILDREN) - k0
    frames = summary["splits"]["train"]["frames"]
    return {"workers": workers, "frames": frames, "seconds": round(wall, 3), "frames_per_s": frames / wall,
            "parent_cpu_s": round(parent, 3), "workers_cpu_s": round(children, 3),
            "cpu_ms_per_frame": round(1000 * (parent + children) / frames, 4), "load_before": round(load, 2)}


def bench_plain(cfg, frames: int) -> dict:
    """Every frame done the plain way: full skinning twice, every ray of the frame cast."""
    from simulate.frames import sample_clip
    from simulate.scan import Scanner
    from simulate.scene import draw_mount, ground_mesh, place_subject, to_sensor
    from simulate.segment import crop_person
    from simulate.sequence import Context

    ctx = Context(cfg)
    clip = ctx.clip_file(Path(cfg.motions.clips[0]))
    gen = np.random.default_rng(0)
    body, sensor, period = ctx.body, ctx.sensor, ctx.frame_period
    mount = draw_mount(cfg.scene.mount, gen)
    starts = np.arange(frames) / ctx.fps
    pose, trans = sample_clip(clip.pose, clip.trans, clip.fps, np.concatenate([starts, starts + period]))
    j0 = body.rest_joints()[0]
    pl = place_subject(cfg.scene.placement, trans[:frames] + j0, 0.0, pose[0, :3], mount, gen)
    R, t = pl.clip_to_sensor()
    ground = to_sensor(ground_mesh(cfg.scene.ground), mount)
    scanner = Scanner(body.faces, body.num_vertices, [(ground.vertices, ground.faces)])
    up = np.linalg.inv(mount.site_to_sensor()[0]).T @ [0.0, 0.0, 1.0]
    t0 = time.perf_counter()
    for k in range(frames):
        v = body.forward(pose[[k, frames + k]], None, trans[[k, frames + k]]).vertices @ R.T + t
        scan = scanner.scan(sensor, v, noise=ctx.noise, seed=k, times=[0.0, period], cull=False)
        crop_person(scan.points, scan.label, cfg.crop, expected=(trans[k] + j0) @ R.T + t,
                    ground=(up, mount.height), gen=gen)
    wall = time.perf_counter() - t0
    return {"frames": frames, "seconds": round(wall, 3), "frames_per_s": frames / wall}


def _assemble_in_memory(cfg, chunks: dict, out: Path) -> None:
    """The split files the way assemble wrote them before it streamed: all at once."""
    from common import layout
    from simulate.assembly import _pad
    from simulate.chunks import load_chunk
    from simulate.config import SPLITS, plan_sequences

    plans = plan_sequences(cfg)
    for split in SPLITS:
        kept = [r for r in (load_chunk(chunks[p.index]) for p in plans if p.split == split)
                if len(r["frames"]["pose"])]
        if kept:
            padded = [_pad(r) for r in kept]
            frames = {k: np.concatenate([f[k] for f, _ in padded]) for k in padded[0][0]}
            ragged = {k: [row for _, rg in padded for row in rg[k]] for k in padded[0][1]}
            layout.write_split(out / f"lidarcap_{split}.hdf5", frames, ragged,
                               {"sequences": json.dumps([r["meta"] for r in kept], sort_keys=True)})


def _status_kib(field: str) -> int:
    with open("/proc/self/status") as fh:
        return int(next(line.split()[1] for line in fh if line.startswith(field + ":")))


def _assemble_peak(way: str, traced: bool, cfg_dict: dict, chunks: dict, out: str) -> dict:
    """Run in a fresh process: the peak memory one way of assembling adds.

    Untraced: the growth of the peak RSS (Linux: the high-water mark is reset through
    /proc/self/clear_refs, since imports leave it above what assembling needs). Traced:
    tracemalloc's peak (numpy and Python objects, not HDF5's own buffers).
    """
    import tracemalloc

    from common.config import from_dict
    from simulate import release, summary  # noqa: F401  (imported by assemble; not counted)
    from simulate.assembly import assemble
    from simulate.chunks import load_chunk
    from simulate.config import SimulateConfig

    cfg = from_dict(SimulateConfig, cfg_dict)
    chunks = {i: Path(p) for i, p in chunks.items()}
    load_chunk(chunks[min(chunks)])
    if traced:
        tracemalloc.start()
    else:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        before = _status_kib("VmRSS")
    t0 = time.perf_counter()
    if way == "streamed":
        assemble(cfg, chunks, Path(out))
    else:
        _assemble_in_memory(cfg, chunks, Path(out))
    wall = time.perf_counter() - t0
    if traced:
        return {"tracemalloc_peak_mb": tracemalloc.get_traced_memory()[1] / 2**20}
    return {"rss_growth_mb": (_status_kib("VmHWM") - before) / 1024, "seconds": round(wall, 3)}


def bench_memory(cfg, tmp: Path) -> dict:
    import dataclasses
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    import h5py

    from common.config import to_dict
    from simulate.chunks import chunk_path
    from simulate.config import plan_sequences
    from simulate.run import generate

    cfg = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, keep_chunks=True))
    summary = generate(cfg, tmp / "mem", progress=False)
    chunks = {p.index: str(chunk_path(tmp / "mem", p.index)) for p in plan_sequences(cfg)}
    out = {"sequences": cfg.train.sequences, "frames": summary["splits"]["train"]["frames"]}
    for way in ("in_memory", "streamed"):
        out[way] = {}
        for traced in (False, True):
            shutil.rmtree(tmp / way, ignore_errors=True)
            with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
                out[way].update(pool.submit(_assemble_peak, way, traced, to_dict(cfg), chunks,
                                            str(tmp / way)).result())
    a, b = tmp / "streamed" / "lidarcap_train.hdf5", tmp / "in_memory" / "lidarcap_train.hdf5"
    with h5py.File(a) as x, h5py.File(b) as y:
        if sorted(x) != sorted(y) or any(not np.array_equal(x[k][()], y[k][()]) for k in x):
            raise SystemExit("memory: the streamed and the in-memory split files differ")
        out["padded_frames"] = len(x["pose"])
    out["file_mb"] = round(a.stat().st_size / 2**20, 1)
    for key in ("rss_growth_mb", "tracemalloc_peak_mb"):
        out[f"ratio_{key}"] = out["in_memory"][key] / out["streamed"][key]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run (under 30 s)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="generate runs per worker count, alternating (default 3)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats: expected at least 1, got {args.repeats}")
    seqs, frames, repeat, plain, mem_seqs = (2, 100, 1, 20, 12) if args.quick else (8, 250, 2, 100, 48)
    print(f"# cpu cores: {os.cpu_count()}; quick: {args.quick}")
    with tempfile.TemporaryDirectory() as tmp:
        clip = make_walk(Path(tmp) / "walk.npz", frames / 10.0 + 1.0)
        cfg = _config(clip, seqs, frames)
        # One BLAS thread, as `generate` runs its sequences (simulate/run.py, _thread_env).
        with threadpool_limits(1):
            seq = bench_sequence(cfg, repeat)
        print("sequence:", json.dumps(seq))
        # The 2-core figure: one worker process per core, as a dataset run uses them. Worker
        # start-up (imports, the body model) costs seconds, too much for a quick run's frames.
        # 32 sequences, so the start-up is a small share of a run.
        if not args.quick:
            runs: dict[int, list[dict]] = {1: [], 2: []}
            for _ in range(args.repeats):
                for w in (1, 2):
                    runs[w].append(bench_generate(_config(clip, 4 * seqs, frames), workers=w))
                    print("generate:", json.dumps(runs[w][-1]))
            best = {w: max(r, key=lambda x: x["frames_per_s"]) for w, r in runs.items()}
            median = {w: float(np.median([x["frames_per_s"] for x in r])) for w, r in runs.items()}
            print(f"end_to_end_2_workers frames_per_s={best[2]['frames_per_s']:.0f} "
                  f"ratio_vs_1_worker={best[2]['frames_per_s'] / best[1]['frames_per_s']:.2f} "
                  f"cpu_per_frame_ratio={best[2]['cpu_ms_per_frame'] / best[1]['cpu_ms_per_frame']:.2f} "
                  f"(fastest of {args.repeats}; medians: 2 workers {median[2]:.0f}, 1 worker {median[1]:.0f}, "
                  f"ratio {median[2] / median[1]:.2f})")
        with threadpool_limits(1):
            base = bench_plain(cfg, plain)
        print("plain:", json.dumps(base))
        mem = bench_memory(_config(clip, mem_seqs, frames), Path(tmp))
        print("memory:", json.dumps(mem))
        print(f"assemble_peak_rss_growth_mb streamed={mem['streamed']['rss_growth_mb']:.1f} "
              f"in_memory={mem['in_memory']['rss_growth_mb']:.1f} ratio={mem['ratio_rss_growth_mb']:.1f}")
        print(f"assemble frames_per_s={mem['frames'] / mem['streamed']['seconds']:.0f} "
              f"(one process, {mem['frames']} frames from chunks to {mem['file_mb']} MB of HDF5; "
              f"ratio_vs_simulate_1_worker={mem['frames'] / mem['streamed']['seconds'] / seq['frames_per_s']:.1f})")
    print(f"frames_per_s={seq['frames_per_s']:.1f} speedup_vs_plain={seq['frames_per_s'] / base['frames_per_s']:.2f}")


if __name__ == "__main__":
    main()
