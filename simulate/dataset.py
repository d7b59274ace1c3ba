"""The synthetic dataset generator: motion clips → posed bodies → scans → LiDARCap files.

Work is split into sequences. Every random draw of sequence i comes from
`SeedSequence(seed, spawn_key=(1, i))` (the subject pool from spawn key (0,)),
so a sequence's bytes never depend on which other sequences ran, in which order
or on which machine. Each finished sequence is cached as a chunk file; the
dataset files are assembled from the chunks in sequence order. Hence `--resume`
(skip cached chunks), `--shard i/N` (sequences with index % N == i) and `merge`
(assemble the chunks of all shards) give the same bytes as one uninterrupted run.

Per sequence: draw a subject (β), a clip and a placement → find each sweep's
firing window on the person (the first and last rays that can reach it) and
sample the clip there (the rolling shutter's two keyframes; keyframes at sweep
start and end would put swinging limbs 1-2 cm off, the chord of their arc) →
skin the body → scan with the ground, occluders and other people → crop the
person → label the frame with the pose at the mean time its points were fired →
fix to 512 points (layout.fix_points_num).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.atomic import LOCK_NAME, atomic_path, locked, staged, sweep_temporaries, write_text
from common.config import ConfigError, choice, from_dict, load_config, rng, to_dict
from common.errors import InputError
from common import layout
from simulate.frames import full_joints, sample_clip, transform_smpl
from simulate.scene import (SceneConfig, StaticMesh, draw_mount, ground_mesh, load_occluders, place_other,
                            place_subject, to_sensor)
from simulate.segment import SegmentConfig, crop_person

SPLITS = ("train", "test")
CONFIG_NAME = "simulate_config.yaml"
CHUNK_DIR = "chunks"
SHARD_MANIFEST = "shard.json"
COMPLETE_MANIFEST = "complete.json"
# Clips drawn for a sequence before giving up on keeping its path within range.
CLIP_ATTEMPTS = 4
# Geometry ids in a scan: the subject is 0 (simulate.scan); then these, in order.
GROUND_LABEL = 1


@dataclass
class MotionConfig:
    """Which motions play: generated kinds (motions.library) and/or clip files."""
    kinds: list[str] = field(default_factory=lambda: ["walk"])
    clips: list[Path] = field(default_factory=list)
    # One weight per kind, then per clip file; empty = all equal.
    weights: list[float] = field(default_factory=list, metadata=rng(0.0, None))
    # Keyword arguments for make_clip, per kind; [low, high] is drawn uniformly per clip.
    style: dict[str, dict[str, Any]] = field(default_factory=dict)
    # Frame rate of generated clips (frames are interpolated to the sensor's sweep times).
    fps: float = field(default=30.0, metadata=rng(1.0, 1000.0))

    def validate(self) -> None:
        n = len(self.kinds) + len(self.clips)
        if n == 0:
            raise ConfigError("expected at least one entry in 'kinds' or 'clips'")
        if self.weights and (len(self.weights) != n or sum(self.weights) <= 0):
            raise ConfigError(f"key 'weights': expected {n} non-negative weights (kinds, then clips) "
                              "with a positive sum")
        unknown = set(self.style) - set(self.kinds)
        if unknown:
            raise ConfigError(f"key 'style': {sorted(unknown)} are not in 'kinds'")
        for kind, style in self.style.items():
            for key, value in style.items():
                if key in ("body", "betas"):
                    raise ConfigError(f"key 'style.{kind}.{key}': set by the simulator (the config's "
                                      "body and each subject's betas)")
                if isinstance(value, list) and (len(value) != 2 or not all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) for x in value) or value[0] > value[1]):
                    raise ConfigError(f"key 'style.{kind}.{key}': expected a value or [low, high], got {value}")


@dataclass
class SubjectsConfig:
    """A pool of subjects (β draws, N(0, betas_std²) per coefficient); each sequence picks one."""
    count: int = field(default=13, metadata=rng(1, 100000))
    betas_std: float = field(default=1.0, metadata=rng(0.0, 5.0))


@dataclass
class SplitConfig:
    sequences: int = field(default=1, metadata=rng(0, 1000000))
    frames: int = field(default=160, metadata=rng(1, 10000000))


@dataclass
class OutputConfig:
    hdf5: bool = True
    release: bool = True
    ply_format: str = field(default="binary", metadata=choice("binary", "ascii"))
    # Variable-length crop points with ring, time, intensity and geometry label.
    raw: bool = True
    imu: bool = False
    summary: bool = True
    summary_scans: int = field(default=4, metadata=rng(0, 64))
    # Keep the per-sequence chunk files after the dataset is assembled.
    keep_chunks: bool = False


@dataclass
class SimulateConfig:
    seed: int = field(default=0, metadata=rng(0, None))
    sensor: str = "ouster-os1-128"
    # Dotted sensor keys set on top of the sensor file (e.g. columns, column_period_s).
    sensor_overrides: dict[str, Any] = field(default_factory=dict)
    # true: the sensor's noise model; false: exact ranges; a mapping: keys of the
    # sensor's noise section (simulate.noise.NoiseConfig) set on top of its defaults.
    noise: bool | dict[str, Any] = True
    body: str = "free"
    scene: SceneConfig = field(default_factory=SceneConfig)
    motions: MotionConfig = field(default_factory=MotionConfig)
    subjects: SubjectsConfig = field(default_factory=SubjectsConfig)
    train: SplitConfig = field(default_factory=lambda: SplitConfig(sequences=4))
    test: SplitConfig = field(default_factory=lambda: SplitConfig(sequences=1))
    # Dataset frame rate; None = the sensor's rotation rate (one frame per sweep).
    fps: float | None = field(default=None, metadata=rng(0.0, 1000.0, lo_open=True))
    empty_frames: str = field(default="skip", metadata=choice("skip", "keep"))
    crop: SegmentConfig = field(default_factory=SegmentConfig)
    # When a frame's label pose is taken: when the sweep passed the subject, or at sweep start / middle.
    label_time: str = field(default="hit", metadata=choice("hit", "start", "mid"))
    # full_joints: the posed skeleton (this project's convention) or J_regressor @ posed
    # vertices (the official dump's get_full_joints); see simulate.frames.full_joints.
    full_joints: str = field(default="skeleton", metadata=choice("skeleton", "regressed"))
    output: OutputConfig = field(default_factory=OutputConfig)

    def validate(self) -> None:
        if self.train.sequences + self.test.sequences == 0:
            raise ConfigError("train.sequences + test.sequences: expected at least one sequence")
        if not (self.output.hdf5 or self.output.release):
            raise ConfigError("output: expected hdf5 and/or release to be true")


# Peak memory while one sequence is simulated and assembled, in copies of its per-frame
# arrays: the sequence as simulated, the chunk read back and its padded copy are held at
# once. Measured: 44 KB per frame (peak RSS, 400 → 1600 frames of one waving sequence at
# 12 m), about 3 x the 13.6 KB of its fixed-size arrays.
MEMORY_COPIES = 3


def frame_bytes(cfg: SimulateConfig) -> int:
    """Bytes of the fixed-size arrays of one frame of a sequence (layout.OFFICIAL_KEYS, the
    extras the simulator writes, and IMU readings when asked for); the variable-length crop
    points come on top."""
    extras = ["seq_id", "frame_id", "distance", "sensor_height", "is_pad"]
    if cfg.output.imu:
        extras += ["imu_acc", "imu_gyro"]
    fixed = sum(8 * int(np.prod(shape)) for shape in layout.OFFICIAL_KEYS.values())
    for key in extras:
        shape, dtype = layout.EXTRA_KEYS[key]
        fixed += np.dtype(dtype).itemsize * int(np.prod(shape))
    return fixed


def available_memory() -> int:
    """Bytes of memory the system can give without swapping (MemAvailable)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def check_memory(cfg: SimulateConfig, workers: int = 1, available: int | None = None) -> None:
    """Refuse a sequence length whose frames would not fit in memory, before anything runs.

    A sequence is simulated and written whole, so its frames must fit; each of `workers`
    processes holds one sequence at a time.
    """
    available = available_memory() if available is None else available
    per = MEMORY_COPIES * frame_bytes(cfg)
    for split in SPLITS:
        sc: SplitConfig = getattr(cfg, split)
        need = sc.frames * per * workers
        if sc.sequences and need > available:
            at_once = f" x {workers} workers" if workers > 1 else ""
            raise ConfigError(
                f"{split}.frames: {sc.frames} frames in one sequence need about {need / 2**30:.1f} GiB of memory "
                f"({per / 1024:.0f} KiB a frame{at_once}) while it is simulated, more than the "
                f"{available / 2**30:.1f} GiB available; use more, shorter sequences ({split}.sequences) "
                f"of at most {available // (per * workers)} frames")


def load_simulate_config(path: str | Path, overrides: dict[str, Any] | None = None) -> SimulateConfig:
    return load_config(SimulateConfig, path, overrides)


def config_text(cfg: SimulateConfig) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=True)


def input_digest(cfg: SimulateConfig) -> str:
    """SHA-256 of the resolved config and the bytes of every input file it names."""
    from motions.body import FREE_BODY_PATH
    from simulate.sensors import PRESET_DIR

    h = hashlib.sha256(config_text(cfg).encode())
    sensor = Path(cfg.sensor) if Path(cfg.sensor).is_file() else PRESET_DIR / f"{cfg.sensor}.yaml"
    body = FREE_BODY_PATH if cfg.body == "free" else Path(cfg.body)
    files = [sensor, body] + list(cfg.motions.clips)
    if cfg.scene.occluders is not None:
        files.append(Path(cfg.scene.occluders))
    for p in files:
        if p.is_file():
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()


# ------------------------------------------------------------------ planning

@dataclass(frozen=True)
class SequencePlan:
    index: int   # global, train first
    split: str
    name: str    # sequence id in the release layout and seq_id in the HDF5 (index + 1)
    frames: int


def plan_sequences(cfg: SimulateConfig) -> list[SequencePlan]:
    plans, i = [], 0
    for split in SPLITS:
        sc: SplitConfig = getattr(cfg, split)
        for _ in range(sc.sequences):
            plans.append(SequencePlan(i, split, str(i + 1), sc.frames))
            i += 1
    return plans


def parse_shard(text: str | None) -> tuple[int, int]:
    """'i/N' with 0 <= i < N; None = the whole job (0/1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise InputError(f"--shard: expected i/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise InputError(f"--shard: expected 0 <= i < N, got {text!r}")
    return i, n


def _streams(seed: int, key: tuple[int, ...], n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed, spawn_key=key).spawn(n)]


# ------------------------------------------------------------------ per-process context

class Context:
    """What every sequence of one config shares: body, sensor, static meshes, subject pool, clip files."""

    def __init__(self, cfg: SimulateConfig):
        from motions.body import load_body_model
        from simulate.sensors import load_sensor

        self.cfg = cfg
        self.body = load_body_model(cfg.body)
        from simulate.scan import resolve_noise

        self.sensor = load_sensor(cfg.sensor, dict(cfg.sensor_overrides) or None)
        # Resolved once, so a bad noise key fails before any work starts.
        self.noise = resolve_noise(self.sensor, cfg.noise)
        self.frame_period = 1.0 / self.sensor.rate_hz
        self.fps = cfg.fps or self.sensor.rate_hz
        if self.fps > self.sensor.rate_hz * (1 + 1e-9):
            raise InputError(f"fps: {self.fps} frames/s exceeds the sensor's {self.sensor.rate_hz} sweeps/s")
        static = []
        if cfg.scene.ground.enabled:
            static.append(ground_mesh(cfg.scene.ground))
        if cfg.scene.occluders is not None:
            static += load_occluders(cfg.scene.occluders, cfg.scene.ground.half_size)
        self.static_site: list[StaticMesh] = static
        (gen,) = _streams(cfg.seed, (0,), 1)
        self.subject_betas = gen.normal(0.0, cfg.subjects.betas_std, (cfg.subjects.count, 10))
        self._clips: dict[Path, Any] = {}
        self._humanoids: dict[int, Any] = {}
        self._skinners: dict[int, Any] = {}

    def skinner(self, subject: int):
        """The fixed-shape skinner of one subject (a few recent ones are kept)."""
        from simulate.skinning import FixedShapeSkinner
        if subject not in self._skinners:
            if len(self._skinners) >= 16:
                self._skinners.pop(next(iter(self._skinners)))
            self._skinners[subject] = FixedShapeSkinner(self.body, self.subject_betas[subject])
        return self._skinners[subject]

    def humanoid(self, subject: int):
        """The MuJoCo humanoid of one subject, built once (for IMU synthesis)."""
        if subject not in self._humanoids:
            from motions.mjcf import build_humanoid
            self._humanoids[subject] = build_humanoid(self.body, self.subject_betas[subject])
        return self._humanoids[subject]

    def clip_file(self, path: Path):
        if path not in self._clips:
            from motions.clips import load_clip
            self._clips[path] = load_clip(path, body=self.body)
        return self._clips[path]

    def check_motions(self) -> None:
        """Load every clip file and make each styled kind at both ends of its style ranges, so
        that a bad entry fails before anything is written, not sequences into a run."""
        from motions.library import canonical_kind, make_clip

        m = self.cfg.motions
        for path in m.clips:
            self.clip_file(Path(path))
        for kind in m.kinds:
            canonical_kind(kind)
            style = m.style.get(kind, {})
            for end in (0, 1) if style else ():
                try:
                    make_clip(kind, 1.0, m.fps, 0, body=self.body,
                              **{k: v[end] if isinstance(v, list) else v for k, v in style.items()})
                except InputError as exc:
                    raise InputError(f"motions.style.{kind}: {exc}") from None


# ------------------------------------------------------------------ one sequence

def _draw_style(style: dict[str, Any], gen: np.random.Generator) -> dict[str, Any]:
    """A [low, high] style value is drawn uniformly per clip; anything else is used as given."""
    return {k: float(gen.uniform(v[0], v[1])) if isinstance(v, list) else v for k, v in sorted(style.items())}


def _draw_clip(ctx: Context, gen: np.random.Generator, seconds: float, betas: np.ndarray):
    """(clip, start time) for about `seconds` of motion: a generated kind or a window of a clip file.

    The clip may be shorter than asked (a short recording); callers shorten the sequence.
    """
    m = ctx.cfg.motions
    options = list(m.kinds) + list(m.clips)
    w = np.asarray(m.weights or [1.0] * len(options), dtype=np.float64)
    k = int(gen.choice(len(options), p=w / w.sum()))
    clip_seed = int(gen.integers(2 ** 31))
    if k < len(m.kinds):
        from motions.library import make_clip
        kind = m.kinds[k]
        style = _draw_style(m.style.get(kind, {}), gen)
        # Two frames of slack past the last sweep so interpolation never runs off the end;
        # the feet are solved on this subject's skeleton.
        clip = make_clip(kind, seconds + 2.0 / m.fps, m.fps, clip_seed, body=ctx.body, betas=betas, **style)
        return clip, 0.0
    clip = ctx.clip_file(Path(options[k]))
    return clip, float(gen.uniform(0.0, max(0.0, clip.duration - seconds)))


class _Posed:
    """A placed clip sampled at given times, skinned on demand in the sensor frame.

    The placement is lifted so that the lowest vertex over all the times touches the ground.
    """

    def __init__(self, ctx: Context, subject: int, clip, start: float, placement, times: np.ndarray,
                 block: int = 256):
        self.skinner = ctx.skinner(subject)
        self.placement = placement
        if len(times) == 0:   # never seen: nothing to ground or scan
            return
        self.pose, self.trans = sample_clip(clip.pose, clip.trans, clip.fps, start + times)
        R, t = placement.clip_to_sensor()
        Rs, _ = placement.mount.site_to_sensor()
        up = Rs @ [0.0, 0.0, 1.0]
        # Site height = up · x_sensor + mount height.
        low = min(float(self.skinner.heights(self.pose[s:s + block], self.trans[s:s + block], up, R, t).min())
                  for s in range(0, len(times), block)) + placement.mount.height
        self.placement = dataclasses.replace(placement, t=placement.t - [0.0, 0.0, low])
        self.R, self.t = self.placement.clip_to_sensor()

    def vertices(self, rows: slice) -> np.ndarray:
        """(V, K, 3) float32 vertices at the times `rows`."""
        return self.skinner.vertices(self.pose[rows], self.trans[rows], self.R, self.t)


def _firing_windows(sensor, pelvis_start: np.ndarray, pelvis_end: np.ndarray, reach: float,
                    group: int = 8) -> np.ndarray:
    """(n, 2) first and last firing time (s from sweep start) of the rays that can reach a body
    within `reach` of its pelvis during each sweep; NaN where no ray can.

    A spinning sensor fires each direction at the same time in every sweep, so one window
    covering `group` consecutive frames serves them all (slightly wider, still exact for
    the keyframes); a pattern sensor's rays change from frame to frame.
    """
    from simulate.raycast import culled_rays

    if sensor.kind != "spinning":
        group = 1
    L = np.linalg.inv(sensor.lidar_to_sensor_matrix)
    out = np.full((len(pelvis_start), 2), np.nan)
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    for k in range(0, len(pelvis_start), group):
        ends = np.concatenate([pelvis_start[k:k + group], pelvis_end[k:k + group]])
        lo, hi = ends.min(axis=0) - reach, ends.max(axis=0) + reach
        corners = (lo + hi) / 2 + signs * (hi - lo) / 2
        c = corners @ L[:3, :3].T + L[:3, 3]
        rays = culled_rays(sensor, c.min(axis=0), c.max(axis=0), frame_index=k)
        if len(rays):
            t0, t1 = float(rays.time.min()), float(rays.time.max())
            out[k:k + group] = t0, max(t1, t0 + 1e-6)   # keyframe times must increase
    return out


def simulate_sequence(ctx: Context, plan: SequencePlan) -> dict[str, Any]:
    """All frames of one sequence: per-frame arrays (kept frames only), ragged crops and metadata."""
    from simulate.scan import Scanner

    cfg = ctx.cfg
    g_subject, g_motion, g_place, g_others, g_scan, g_crop, g_fix = _streams(cfg.seed, (1, plan.index), 7)
    subject = int(g_subject.integers(cfg.subjects.count))
    betas = ctx.subject_betas[subject]
    period = ctx.frame_period
    n = plan.frames
    mount = draw_mount(cfg.scene.mount, g_place)
    j0 = ctx.body.rest_joints(betas)[0]
    asked = n
    # A clip whose path cannot stay within the distance range is replaced by another draw.
    for attempt in range(CLIP_ATTEMPTS):
        seconds = (asked - 1) / ctx.fps + period
        clip, start = _draw_clip(ctx, g_motion, seconds, betas)
        # A recording shorter than asked gives a shorter sequence.
        n = min(asked, int(np.floor((clip.duration - start - period) * ctx.fps + 1e-9)) + 1)
        if n < 1:
            raise InputError(f"{clip.source or clip.kind}: the clip lasts {clip.duration:.2f} s, shorter than "
                             f"one {period:.3f} s sweep")
        starts = np.arange(n) / ctx.fps
        seconds = starts[-1] + period
        pose_s, trans_s = sample_clip(clip.pose, clip.trans, clip.fps, start + starts)
        pelvis = trans_s + j0
        try:
            placement = place_subject(cfg.scene.placement, pelvis, 0.0, pose_s[0, :3], mount, g_place,
                                      what=f"sequence {plan.name} ({clip.kind or clip.source})")
            break
        except InputError:
            if attempt == CLIP_ATTEMPTS - 1:
                raise
    # Rolling shutter: the body's keyframes bracket the time window in which rays can
    # reach it (a few ms for a person at 12-28 m), so linear interpolation between them
    # is exact to well under a millimetre even for swinging limbs.
    R0, t0 = placement.clip_to_sensor()
    ends = sample_clip(clip.pose, clip.trans, clip.fps, start + starts + period)[1] + j0
    reach = float(np.ptp(ctx.body.rest_vertices(betas)[:, 1]))   # no vertex is farther from the pelvis
    windows = _firing_windows(ctx.sensor, pelvis @ R0.T + t0, ends @ R0.T + t0, reach)
    seen = np.flatnonzero(np.isfinite(windows[:, 0]))
    key_times = (starts[seen, None] + windows[seen]).ravel()
    body = _Posed(ctx, subject, clip, start, placement, key_times)
    placement = body.placement
    subject_xy = placement.site_points(pelvis)[:, :2]

    others: list[_Posed] = []   # other people, at the same keyframe times
    lo, hi = cfg.scene.others.count
    for _ in range(int(g_others.integers(lo, hi + 1))):
        o_subject = int(g_others.integers(cfg.subjects.count))
        o_betas = ctx.subject_betas[o_subject]
        o_clip, o_start = _draw_clip(ctx, g_others, seconds, o_betas)
        if o_clip.duration - o_start < seconds:
            continue   # too short a recording to walk through the whole sequence
        o_pose, o_trans = sample_clip(o_clip.pose, o_clip.trans, o_clip.fps, o_start + starts)
        o_pl = place_other(cfg.scene.others, cfg.scene.placement, placement, subject_xy,
                           o_trans + ctx.body.rest_joints(o_betas)[0], 0.0, o_pose[0, :3], g_others)
        if o_pl is not None and len(seen):
            others.append(_Posed(ctx, o_subject, o_clip, o_start, o_pl, key_times))

    static = [to_sensor(m, mount) for m in ctx.static_site]
    Rs, _ = mount.site_to_sensor()
    ground_plane = (Rs @ [0.0, 0.0, 1.0], mount.height)   # n·x + d = 0 in the sensor frame
    R, t = placement.clip_to_sensor()
    pelvis_sensor = pelvis @ R.T + t
    frame_seeds = g_scan.integers(0, 2 ** 63, n)
    static_extras = [(m.vertices, m.faces) for m in static]
    faces = ctx.body.faces
    # One scene per sequence, refit per frame: the subject and the other people deform.
    movers = [(np.zeros((2, ctx.body.num_vertices, 3)), faces) for _ in others]
    scanner = Scanner(faces, ctx.body.num_vertices, static_extras + movers)

    offsets = np.full(n, 0.0 if cfg.label_time == "start" else 0.5 * period)
    empty = np.zeros(0)
    crops = [{"points": np.zeros((0, 3)), "ring": empty, "time": empty, "intensity": empty, "label": empty}] * n
    block = 8   # frames per skinning batch: small enough that a frame's strided slice stays cache- and TLB-friendly
    for b0 in range(0, len(seen), block):
        verts = body.vertices(slice(2 * b0, 2 * (b0 + block)))
        o_verts = [o.vertices(slice(2 * b0, 2 * (b0 + block))) for o in others]
        for j, k in enumerate(seen[b0:b0 + block]):
            scan = scanner.scan(ctx.sensor, verts[:, 2 * j:2 * j + 2].transpose(1, 0, 2), noise=ctx.noise,
                                seed=int(frame_seeds[k]), times=windows[k], frame_index=int(k),
                                extra_vertices=[v[:, 2 * j:2 * j + 2].transpose(1, 0, 2) for v in o_verts] or None)
            on_body = scan.label == 0
            if cfg.label_time == "hit" and on_body.any():
                offsets[k] = float(scan.time[on_body].mean())
            idx = crop_person(scan.points, scan.label, cfg.crop, expected=pelvis_sensor[k],
                              ground=ground_plane, gen=g_crop)
            crops[k] = {"points": scan.points[idx], "ring": scan.ring[idx], "time": scan.time[idx],
                        "intensity": scan.intensity[idx], "label": scan.label[idx]}

    # Labels: the pose when the sweep passed over the subject, in the LiDAR frame.
    pose_c, trans_c = sample_clip(clip.pose, clip.trans, clip.fps, start + starts + offsets)
    pose, trans = transform_smpl(pose_c, trans_c, j0, R, t)
    distance = np.linalg.norm(placement.site_points(trans_c + j0)[:, :2], axis=1)

    counts = np.array([len(c["points"]) for c in crops])
    keep = np.flatnonzero(counts > 0) if cfg.empty_frames == "skip" else np.arange(n)
    clouds = np.zeros((len(keep), layout.NUM_POINTS, 3))
    for i, k in enumerate(keep):
        if counts[k]:
            clouds[i] = layout.fix_points_num(crops[k]["points"], g_fix)
    frames = {
        "pose": pose[keep], "shape": np.tile(betas, (len(keep), 1)), "trans": trans[keep],
        "point_clouds": clouds, "points_num": np.minimum(counts[keep], layout.NUM_POINTS).astype(np.float64),
        "full_joints": full_joints(ctx.body, pose[keep], cfg.full_joints) if len(keep) else np.zeros((0, 24, 3)),
        "seq_id": np.full(len(keep), int(plan.name)), "frame_id": keep.astype(np.int64),
        "distance": distance[keep], "sensor_height": np.full(len(keep), mount.height),
    }
    if cfg.output.imu:
        acc, gyro = _imu(ctx, clip, subject, start + starts + offsets)
        frames["imu_acc"], frames["imu_gyro"] = acc[keep], gyro[keep]
    ragged = {
        "raw_points": [crops[k]["points"] for k in keep], "raw_ring": [crops[k]["ring"] for k in keep],
        "raw_time": [crops[k]["time"] for k in keep], "raw_intensity": [crops[k]["intensity"] for k in keep],
        "raw_label": [crops[k]["label"] for k in keep],
    }
    meta = {
        "name": plan.name, "split": plan.split, "index": plan.index, "kind": clip.kind, "source": clip.source,
        "clip_start_s": start, "subject": subject, "sensor_height": mount.height, "tilt_deg": mount.tilt_deg,
        "bearing_deg": float(np.degrees(placement.bearing)), "heading_deg": float(np.degrees(placement.heading)),
        "centre_distance": placement.distance, "frames": n, "kept": int(len(keep)),
        "empty": int(np.count_nonzero(counts == 0)), "others": len(others),
    }
    return {"frames": frames, "ragged": ragged, "meta": meta}


def _imu(ctx: Context, clip, subject: int, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IMU readings of the clip, interpolated at `times`.

    Readings are in each segment's own frame, so the placement (a turn about
    the vertical and a shift) does not change them; they are computed at the
    clip's rate, where finite differences are accurate, not at 10 Hz.
    """
    from motions.imu import synthesize_imu
    acc, gyro = synthesize_imu(ctx.body, clip, ctx.subject_betas[subject], humanoid=ctx.humanoid(subject))
    x = np.arange(len(acc)) / clip.fps

    def interp(a):
        flat = a.reshape(len(a), -1)
        return np.stack([np.interp(times, x, flat[:, i]) for i in range(flat.shape[1])], 1).reshape(
            (len(times),) + a.shape[1:])
    return interp(acc), interp(gyro)


# ------------------------------------------------------------------ chunk files

def chunk_path(out: Path, index: int) -> Path:
    return out / CHUNK_DIR / f"seq_{index:06d}.npz"


def save_chunk(path: Path, result: dict[str, Any]) -> None:
    arrays = {f"f_{k}": v for k, v in result["frames"].items()}
    for k, rows in result["ragged"].items():
        shape, dtype = layout.RAGGED_KEYS[k]
        rows = [np.asarray(r, dtype=dtype).reshape((-1,) + shape) for r in rows]
        arrays[f"r_{k}"] = np.concatenate(rows) if rows else np.zeros((0,) + shape, dtype)
        arrays[f"o_{k}"] = np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64)
    arrays["meta"] = np.array(json.dumps(result["meta"], sort_keys=True))
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


# Per-frame arrays every chunk holds (simulate_sequence); _pad adds is_pad.
CHUNK_FRAME_KEYS = tuple(layout.OFFICIAL_KEYS) + ("seq_id", "frame_id", "distance", "sensor_height")


def load_chunk(path: Path, plan: SequencePlan | None = None) -> dict[str, Any]:
    """A sequence from its chunk file, checked before any of it is used.

    Chunks may come from other machines (merge), and their sequence name and frame
    numbers become paths of the release layout: a chunk must hold a valid sequence name
    (the sequence of `plan`, when given: its name, index and split) and whole, finite
    arrays of the layout's shapes.
    """
    def bad(field: str, expected: str, got: object) -> InputError:
        return InputError(f"{path}: field '{field}': expected {expected}, got {got}; "
                          "delete the chunk and run its simulation again with --resume")
    try:
        z = np.load(path, allow_pickle=False)
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive")
        with z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: unreadable chunk file ({exc}); delete it and run its simulation "
                         "again with --resume") from None
    if not isinstance(meta, dict):
        raise bad("meta", "a JSON object", type(meta).__name__)
    layout.check_sequence_name(meta.get("name"), f"{path}: field 'meta.name'")
    for key in ("name", "index", "split") if plan is not None else ():
        if meta.get(key) != getattr(plan, key):
            raise bad(f"meta.{key}", f"{getattr(plan, key)!r} (sequence {plan.name} of this config)",
                      repr(meta.get(key)))
    for key in ("empty", "tilt_deg"):   # read by the summary
        if not isinstance(meta.get(key), (int, float)) or isinstance(meta.get(key), bool):
            raise bad(f"meta.{key}", "a number", repr(meta.get(key)))
    frames = {k[2:]: v for k, v in arrays.items() if k.startswith("f_")}
    missing = [k for k in CHUNK_FRAME_KEYS if k not in frames]
    if missing:
        raise bad("f_" + missing[0], "a per-frame array", "none")
    n = len(frames["pose"])
    for key, arr in frames.items():
        shape = layout.OFFICIAL_KEYS.get(key, layout.EXTRA_KEYS.get(key, (None,))[0])
        if shape is None:
            raise bad(f"f_{key}", "a per-frame array of the layout", "an unknown key")
        layout.check_rows(key, arr, shape, n, str(path))
    fid = frames["frame_id"]
    if fid.dtype.kind not in "iu" or np.any(fid < 0):
        raise bad("f_frame_id", "integers >= 0 (they name the release files)",
                  f"dtype {fid.dtype}" if fid.dtype.kind not in "iu" else int(fid.min()))
    ragged = {}
    for key, (shape, _) in layout.RAGGED_KEYS.items():
        flat, off = arrays.get(f"r_{key}"), arrays.get(f"o_{key}")
        if flat is None or off is None or flat.shape[1:] != shape:
            raise bad(f"r_{key}", f"rows of shape {shape} and their offsets o_{key}",
                      "none" if flat is None or off is None else f"shape {flat.shape}")
        if (off.shape != (n + 1,) or off.dtype.kind not in "iu" or off[0] != 0 or off[-1] != len(flat)
                or np.any(np.diff(off) < 0)):
            raise bad(f"o_{key}", f"{n + 1} increasing offsets from 0 to {len(flat)}", f"shape {off.shape}")
        ragged[key] = [flat[off[i]:off[i + 1]] for i in range(n)]
    return {"frames": frames, "ragged": ragged, "meta": meta}


# ------------------------------------------------------------------ running

_WORKER: Context | None = None
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _init_worker(cfg_dict: dict) -> None:
    global _WORKER
    _WORKER = Context(from_dict(SimulateConfig, cfg_dict))


def _work(out: str, plan: SequencePlan) -> int:
    save_chunk(chunk_path(Path(out), plan.index), simulate_sequence(_WORKER, plan))
    return plan.frames


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None


def _check_empty(out: Path) -> None:
    # A lock file alone is what a run killed while starting leaves.
    if out.exists() and (not out.is_dir() or any(p.name != LOCK_NAME for p in out.iterdir())):
        raise InputError(f"{out}: exists and is not empty; choose an empty or new --out")


def _check_out(out: Path, digest: str, shard: tuple[int, int], resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: --out must be a directory, not a file")
    run = out / "run.json"
    if not run.is_file():
        _check_empty(out)
        return
    if not resume:
        raise InputError(f"{out}: already holds a simulation; pass --resume to continue it "
                         "or choose an empty --out")
    stored = _read_json(run)
    if not isinstance(stored, dict):
        raise InputError(f"{run}: expected a JSON object with 'digest' and 'shard', got {type(stored).__name__}")
    if stored.get("digest") != digest:
        raise InputError(f"{out}: was started with a different config or input files; "
                         "--resume needs the same ones (or choose an empty --out)")
    if stored.get("shard") != list(shard):
        raise InputError(f"{out}: was started as shard {stored.get('shard')}, not {list(shard)}")


def _finished(out: Path) -> dict | None:
    """The summary of the finished run in `out` ({} when it wrote none), or None."""
    if not (out / COMPLETE_MANIFEST).is_file():
        return None
    return _read_json(out / "summary.json") if (out / "summary.json").is_file() else {}


def _simulate_chunks(cfg: SimulateConfig, ctx: Context, out: Path, todo: list[SequencePlan], workers: int,
                     bar) -> None:
    """Simulate the sequences `todo` into their chunk files, in `workers` processes."""
    if workers <= 1 or len(todo) <= 1:
        for plan in todo:
            save_chunk(chunk_path(out, plan.index), simulate_sequence(ctx, plan))
            bar.update(plan.frames)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    # One BLAS thread per worker: the workers already fill the cores.
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_init_worker, initargs=(to_dict(cfg),)) as pool:
            for fut in as_completed([pool.submit(_work, str(out), p) for p in todo]):
                bar.update(fut.result())
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def generate(cfg: SimulateConfig, out: str | Path, *, resume: bool = False, shard: str | None = None,
             workers: int = 1, progress: bool = True) -> dict:
    """Run (or continue) a simulation into `out`. Returns the summary (or the shard's manifest).

    Nothing is written until every input has been loaded and checked; `out` is locked for
    the run, and the dataset files appear together once all are written.
    """
    from tqdm import tqdm

    out = Path(out)
    part = parse_shard(shard)
    digest = input_digest(cfg)
    _check_out(out, digest, part, resume)
    if (done := _finished(out)) is not None:
        return done
    check_memory(cfg, workers)
    ctx = Context(cfg)
    ctx.check_motions()
    with locked(out):
        # Again under the lock: another run may have started or finished here meanwhile.
        _check_out(out, digest, part, resume)
        if (done := _finished(out)) is not None:
            return done
        sweep_temporaries(out)
        write_text(out / CONFIG_NAME, config_text(cfg))
        write_text(out / "run.json", json.dumps({"digest": digest, "shard": list(part)}))
        plans = [p for p in plan_sequences(cfg) if p.index % part[1] == part[0]]
        todo = [p for p in plans if not chunk_path(out, p.index).is_file()]
        total = sum(p.frames for p in plans)
        with tqdm(total=total, initial=total - sum(p.frames for p in todo), unit="frame", desc="simulate",
                  disable=not progress) as bar:
            _simulate_chunks(cfg, ctx, out, todo, workers, bar)
        if part[1] > 1:
            manifest = {"digest": digest, "shard": list(part), "sequences": [p.index for p in plans]}
            write_text(out / SHARD_MANIFEST, json.dumps(manifest))
            return manifest
        with staged(out, "assemble") as stage:
            summary = assemble(cfg, {p.index: chunk_path(out, p.index) for p in plans}, stage)
        _finish(cfg, out, digest, [out])
    return summary


def _shard_manifest(shard_dir: Path) -> dict:
    path = shard_dir / SHARD_MANIFEST
    if not path.is_file():
        raise InputError(f"{shard_dir}: not a finished shard (no {SHARD_MANIFEST}); run it to the end "
                         "with --resume first")
    m = _read_json(path)

    def whole(x: object) -> bool:
        return isinstance(x, int) and not isinstance(x, bool) and x >= 0
    if not (isinstance(m, dict) and isinstance(m.get("digest"), str)
            and isinstance(m.get("shard"), list) and len(m["shard"]) == 2 and all(map(whole, m["shard"]))
            and m["shard"][0] < m["shard"][1]
            and isinstance(m.get("sequences"), list) and all(map(whole, m["sequences"]))):
        raise InputError(f"{path}: expected {{\"digest\": text, \"shard\": [i, N], \"sequences\": [index, ...]}} "
                         "as `simulate --shard` writes it")
    return m


def merge(shard_dirs: list[str | Path], out: str | Path) -> dict:
    """Assemble the chunks of shards 0..N-1 of one simulation into the dataset one run would give.

    `out` is locked while it is written, and holds nothing unless the merge succeeds.
    """
    dirs = [Path(d) for d in shard_dirs]
    manifests = [_shard_manifest(d) for d in dirs]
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
    _check_empty(out)
    owner = {i: d for d, m in zip(dirs, manifests) for i in m["sequences"]}
    chunks = {}
    for plan in plan_sequences(cfg):
        path = chunk_path(owner.get(plan.index, dirs[0]), plan.index)
        if plan.index not in owner or not path.is_file():
            raise InputError(f"{path}: missing chunk of sequence {plan.name}")
        chunks[plan.index] = path
    digest = digests.pop()
    with locked(out):
        _check_empty(out)
        with staged(out, "merge") as stage:
            write_text(stage / CONFIG_NAME, config_text(cfg))
            write_text(stage / "run.json", json.dumps({"digest": digest, "shard": [0, 1]}))
            summary = assemble(cfg, chunks, stage)
        _finish(cfg, out, digest, [])
    return summary


def _finish(cfg: SimulateConfig, out: Path, digest: str, chunk_roots: list[Path]) -> None:
    write_text(out / COMPLETE_MANIFEST, json.dumps({"digest": digest}))
    if not cfg.output.keep_chunks:
        for root in chunk_roots:
            for p in sorted((root / CHUNK_DIR).glob("seq_*.npz")):
                p.unlink()
            if (root / CHUNK_DIR).is_dir() and not any((root / CHUNK_DIR).iterdir()):
                (root / CHUNK_DIR).rmdir()


# ------------------------------------------------------------------ assembling

def _pad(result: dict[str, Any]) -> tuple[dict[str, np.ndarray], dict[str, list]]:
    """One sequence padded to whole T = 16 windows by repeating its last frame (the official dump's rule)."""
    n = len(result["frames"]["pose"])
    idx = layout.pad_to_windows(n)
    frames = {k: v[idx] for k, v in result["frames"].items()}
    frames["is_pad"] = np.arange(len(idx)) >= n
    ragged = {k: [rows[i] for i in idx] for k, rows in result["ragged"].items()}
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
    stats, plot_data, candidates = {}, {}, []
    edges = list(cfg.scene.placement.table_edges)
    for split in SPLITS:
        metas, names, counts, dist = [], [], [], []
        with contextlib.ExitStack() as stack:
            writer = None
            for plan in (p for p in plans if p.split == split):
                r = load_chunk(chunks[plan.index], plan)
                metas.append(r["meta"])
                sizes = np.array([len(pts) for pts in r["ragged"]["raw_points"]], dtype=int)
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
                            "generator": "lidarcap-synth simulate", "config": config_text(cfg),
                            "sensor": cfg.sensor, "full_joints": cfg.full_joints}))
                    frames, ragged = _pad(r)
                    writer.append(frames, ragged if cfg.output.raw else None)
                if cfg.output.release:
                    f = r["frames"]
                    release.write_sequence(out, plan.name, f["frame_id"], r["ragged"]["raw_points"],
                                           f["pose"], f["shape"], f["trans"], cfg.output.ply_format == "binary")
            if writer is not None:
                writer.attrs["sequences"] = json.dumps(metas, sort_keys=True)
        if cfg.output.release:
            release.write_split_list(out, split, names)
        counts = np.concatenate(counts or [[]]).astype(int)
        dist = np.concatenate(dist or [[]])
        stats[split] = summ.split_stats(counts, dist, edges)
        stats[split]["sequences"] = len(metas)
        stats[split]["sequences_without_frames"] = len(metas) - len(names)
        stats[split]["empty_frames_seen"] = int(sum(m["empty"] for m in metas))
        plot_data[split] = (counts, dist)
    result = {"sensor": cfg.sensor, "fps": cfg.fps, "empty_frames": cfg.empty_frames, "splits": stats}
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
            R, _ = Mount(float(f["sensor_height"][i]), r["meta"]["tilt_deg"]).site_to_sensor()
            pts = r["ragged"]["raw_points"][i]
            out[slot] = {"points": pts, "vertices": verts, "up": R @ [0.0, 0.0, 1.0],
                         "title": f"{split} seq {r['meta']['name']} frame {int(f['frame_id'][i]) + 1}\n"
                                  f"{f['distance'][i]:.1f} m, {len(pts)} points"}
    return out
