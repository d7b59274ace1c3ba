"""One sequence of the synthetic dataset: a subject, a clip and a placement, scanned frame by frame.

Every random draw of sequence i comes from `SeedSequence(seed, spawn_key=(1, i))` (the
subject pool's shapes from spawn key (0,), their outfits from (2,)), so a sequence's bytes never depend on which other
sequences ran, in which order or on which machine. Its eight streams are, in spawn order:
subject, motion, placement, other people, scan, crop, 512-point fix and (spawned last, so
the first seven are those of a config without it) its sensor, drawn from a mixture or
randomization ranges (simulate.sensor_mix; unused for a single sensor).

Per sequence: draw a subject (β), a clip and a placement → find each sweep's
firing window on the person (the first and last rays that can reach it) and
sample the clip there (the rolling shutter's two keyframes; keyframes at sweep
start and end would put swinging limbs 1-2 cm off, the chord of their arc) →
skin the body → scan with the ground, occluders and other people → crop the
person → label the frame with the pose at the mean time its points were fired →
fix to 512 points (layout.fix_points_index), the per-point labels with them:
`body_label` the SMPL part of the hit triangle (motions.parts.triangle_parts; -1 for a
cropped point on the ground or an occluder) and `boundary_label` 1 where the beam's
footprint straddled an edge (simulate.scan.Scan.boundary; always 0 for a sensor without
beam divergence).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import InputError
from common import layout
from simulate.config import SequencePlan, SimulateConfig
from simulate.frames import sample_clip, sample_trans, transform_smpl
from simulate.rng import FrameGenerators
from simulate.scene import Mount, StaticMesh, draw_mount, ground_mesh, load_occluders, place_other, place_subject, to_sensor
from simulate.segment import crop_person
from simulate.sensor_mix import SensorDraw, SensorSet

# Clips drawn for a sequence before giving up on keeping its path within range.
CLIP_ATTEMPTS = 4


def _streams(seed: int, key: tuple[int, ...], n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed, spawn_key=key).spawn(n)]


# The sensor's stream among a sequence's streams (see the module docstring).
SENSOR_STREAM = 7


def sequence_streams(seed: int, index: int) -> list[np.random.Generator]:
    """The eight random streams of sequence `index`, in spawn order."""
    return _streams(seed, (1, index), SENSOR_STREAM + 1)


class Context:
    """What every sequence of one config shares: body, sensor, static meshes, subject pool, clip files."""

    def __init__(self, cfg: SimulateConfig):
        from motions.body import load_body_model

        self.cfg = cfg
        self.body = load_body_model(cfg.body)
        from motions.parts import HEAD, clothing_regions, triangle_parts
        from simulate.reflectivity import draw_outfits

        self.parts = triangle_parts(self.body.faces, self.body.data.weights)
        self.regions = clothing_regions(self.body.faces, self.body.data.weights, self.body.rest_vertices(),
                                        self.body.rest_joints()[HEAD])
        from simulate.noise import resolve_noise

        # Every entry of a mixture and every mode its ranges allow, loaded (and checked) once.
        self.sensors = SensorSet(cfg.sensor, cfg.sensor_overrides, cfg.noise, cfg.scene.mount.heights, cfg.fps)
        # The sensor of a single-sensor config (a mixture's first entry).
        self.sensor = self.sensors.base[0]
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
        (gen,) = _streams(cfg.seed, (2,), 1)
        # (count, 5) reflectivity per subject and clothing region; None: the sensor's body value.
        self.outfits = draw_outfits(cfg.subjects.clothing, cfg.subjects.count, gen) \
            if cfg.subjects.clothing.enabled else None
        self._reflectivity: dict[int, np.ndarray] = {}
        self._clips: dict[Path, Any] = {}
        self._humanoids: dict[int, Any] = {}
        self._skinners: dict[int, Any] = {}

    def sequence_sensor(self, gen: np.random.Generator) -> tuple[SensorDraw | None, Any, Any]:
        """(draw, sensor, noise model) of one sequence, from its sensor stream `gen`; the
        draw is None for a single sensor, which draws nothing."""
        if self.sensors.mix.plain:
            return None, self.sensor, self.noise
        draw = self.sensors.draw(gen)
        return (draw,) + self.sensors.variant(draw)

    def skinner(self, subject: int):
        """The fixed-shape skinner of one subject (a few recent ones are kept)."""
        from simulate.skinning import FixedShapeSkinner
        if subject not in self._skinners:
            if len(self._skinners) >= 16:
                self._skinners.pop(next(iter(self._skinners)))
            self._skinners[subject] = FixedShapeSkinner(self.body, self.subject_betas[subject])
        return self._skinners[subject]

    def reflectivity(self, subject: int) -> np.ndarray | None:
        """(F,) reflectivity of each body triangle in this subject's outfit (None without outfits)."""
        if self.outfits is None:
            return None
        if subject not in self._reflectivity:
            from simulate.reflectivity import triangle_reflectivity
            self._reflectivity[subject] = triangle_reflectivity(self.regions, self.outfits[subject])
        return self._reflectivity[subject]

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
        # The joints' transforms, turned into the sensor frame, once: the same poses are
        # grounded, then skinned.
        G = self.skinner.transforms(self.pose)
        R, t = placement.clip_to_sensor()
        self.rotated = self.skinner.rotate(G, R)
        Rs, _ = placement.mount.site_to_sensor()
        up = Rs @ [0.0, 0.0, 1.0]
        # Site height = up · x_sensor + mount height.
        low = self.skinner.lowest(self.pose, self.trans, up, R, t, rotated=self.rotated, block=block) \
            + placement.mount.height
        self.placement = dataclasses.replace(placement, t=placement.t - [0.0, 0.0, low])
        self.R, self.t = self.placement.clip_to_sensor()
        if not np.array_equal(self.R, R):   # the lift moves the body; it should not turn it
            self.rotated = self.skinner.rotate(G, self.R)

    def vertices(self, rows: slice) -> np.ndarray:
        """(V, K, 3) float32 vertices at the times `rows`."""
        return self.skinner.vertices(self.pose[rows], self.trans[rows], self.R, self.t, rotated=self.rotated[rows])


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
    g_subject, g_motion, g_place, g_others, g_scan, g_crop, g_fix, g_sensor = sequence_streams(cfg.seed, plan.index)
    draw, sensor, noise = ctx.sequence_sensor(g_sensor)
    subject = int(g_subject.integers(cfg.subjects.count))
    betas = ctx.subject_betas[subject]
    period = 1.0 / sensor.rate_hz
    fps = cfg.fps or sensor.rate_hz
    n = plan.frames
    mount = draw_mount(cfg.scene.mount, g_place)
    if draw is not None:
        mount = Mount(mount.height + draw.height_m, mount.tilt_deg + draw.pitch_deg, draw.roll_deg)
    j0 = ctx.body.rest_joints(betas)[0]
    asked = n
    # A clip whose path cannot stay within the distance range is replaced by another draw.
    for attempt in range(CLIP_ATTEMPTS):
        seconds = (asked - 1) / fps + period
        clip, start = _draw_clip(ctx, g_motion, seconds, betas)
        # A recording shorter than asked gives a shorter sequence.
        n = min(asked, int(np.floor((clip.duration - start - period) * fps + 1e-9)) + 1)
        if n < 1:
            raise InputError(f"{clip.source or clip.kind}: the clip lasts {clip.duration:.2f} s, shorter than "
                             f"one {period:.3f} s sweep")
        starts = np.arange(n) / fps
        seconds = starts[-1] + period
        pelvis = sample_trans(clip.trans, clip.fps, start + starts) + j0
        root = sample_clip(clip.pose, clip.trans, clip.fps, start + starts[:1])[0][0, :3]
        try:
            placement = place_subject(cfg.scene.placement, pelvis, 0.0, root, mount, g_place,
                                      what=f"sequence {plan.name} ({clip.kind or clip.source})")
            break
        except InputError:
            if attempt == CLIP_ATTEMPTS - 1:
                raise
    # Rolling shutter: the body's keyframes bracket the time window in which rays can
    # reach it (a few ms for a person at 12-28 m), so linear interpolation between them
    # is exact to well under a millimetre even for swinging limbs.
    R0, t0 = placement.clip_to_sensor()
    ends = sample_trans(clip.trans, clip.fps, start + starts + period) + j0
    reach = float(np.ptp(ctx.body.rest_vertices(betas)[:, 1]))   # no vertex is farther from the pelvis
    windows = _firing_windows(sensor, pelvis @ R0.T + t0, ends @ R0.T + t0, reach)
    seen = np.flatnonzero(np.isfinite(windows[:, 0]))
    key_times = (starts[seen, None] + windows[seen]).ravel()
    body = _Posed(ctx, subject, clip, start, placement, key_times)
    placement = body.placement
    subject_xy = placement.site_points(pelvis)[:, :2]

    others: list[_Posed] = []   # other people, at the same keyframe times
    other_subjects: list[int] = []
    lo, hi = cfg.scene.others.count
    for _ in range(int(g_others.integers(lo, hi + 1))):
        o_subject = int(g_others.integers(cfg.subjects.count))
        o_betas = ctx.subject_betas[o_subject]
        o_clip, o_start = _draw_clip(ctx, g_others, seconds, o_betas)
        if o_clip.duration - o_start < seconds:
            continue   # too short a recording to walk through the whole sequence
        o_trans = sample_trans(o_clip.trans, o_clip.fps, o_start + starts)
        o_root = sample_clip(o_clip.pose, o_clip.trans, o_clip.fps, o_start + starts[:1])[0][0, :3]
        o_pl = place_other(cfg.scene.others, cfg.scene.placement, placement, subject_xy,
                           o_trans + ctx.body.rest_joints(o_betas)[0], 0.0, o_root, g_others)
        if o_pl is not None and len(seen):
            others.append(_Posed(ctx, o_subject, o_clip, o_start, o_pl, key_times))
            other_subjects.append(o_subject)

    static = [to_sensor(m, mount) for m in ctx.static_site]
    Rs, _ = mount.site_to_sensor()
    ground_plane = (Rs @ [0.0, 0.0, 1.0], mount.height)   # n·x + d = 0 in the sensor frame
    R, t = placement.clip_to_sensor()
    pelvis_sensor = pelvis @ R.T + t
    # Each frame's noise from default_rng(its seed), built the fast way (simulate.rng).
    frame_rng = FrameGenerators(g_scan.integers(0, 2 ** 63, n))
    static_extras = [(m.vertices, m.faces) for m in static]
    faces = ctx.body.faces
    # One scene per sequence, refit per frame: the subject and the other people deform.
    movers = [(np.zeros((2, ctx.body.num_vertices, 3)), faces) + (() if ctx.outfits is None else (ctx.reflectivity(o),))
              for o in other_subjects]
    reflectivity = ctx.reflectivity(subject)
    scanner = Scanner(faces, ctx.body.num_vertices, static_extras + movers, parts=ctx.parts,
                      extra_parts=[None] * len(static_extras) + [ctx.parts] * len(movers))

    offsets = np.full(n, 0.0 if cfg.label_time == "start" else 0.5 * period)
    empty = np.zeros(0)
    crops = [{"points": np.zeros((0, 3)), "ring": empty, "column": empty, "time": empty, "intensity": empty,
              "label": empty, "part": empty, "boundary": empty}] * n
    block = 8   # frames per skinning batch: small enough that a frame's strided slice stays cache- and TLB-friendly
    for b0 in range(0, len(seen), block):
        verts = body.vertices(slice(2 * b0, 2 * (b0 + block)))
        o_verts = [o.vertices(slice(2 * b0, 2 * (b0 + block))) for o in others]
        for j, k in enumerate(seen[b0:b0 + block]):
            scan = scanner.scan(sensor, verts[:, 2 * j:2 * j + 2].transpose(1, 0, 2), noise=noise,
                                seed=frame_rng(k), times=windows[k], frame_index=int(k),
                                reflectivity=reflectivity,
                                extra_vertices=[v[:, 2 * j:2 * j + 2].transpose(1, 0, 2) for v in o_verts] or None)
            on_body = scan.label == 0
            if cfg.label_time == "hit" and on_body.any():
                hit_times = scan.time[on_body]
                offsets[k] = float(hit_times.sum()) / len(hit_times)     # np.mean's value, without its overhead
            idx = crop_person(scan.points, scan.label, cfg.crop, expected=pelvis_sensor[k],
                              ground=ground_plane, gen=g_crop)
            crops[k] = {"points": scan.points[idx], "ring": scan.ring[idx], "column": scan.column[idx],
                        "time": scan.time[idx],
                        "intensity": scan.intensity[idx], "label": scan.label[idx],
                        "part": scan.part[idx], "boundary": scan.boundary[idx]}

    # Labels: the pose when the sweep passed over the subject, in the LiDAR frame.
    pose_c, trans_c = sample_clip(clip.pose, clip.trans, clip.fps, start + starts + offsets)
    pose, trans = transform_smpl(pose_c, trans_c, j0, R, t)
    distance = np.linalg.norm(placement.site_points(trans_c + j0)[:, :2], axis=1)

    counts = np.array([len(c["points"]) for c in crops])
    keep = np.flatnonzero(counts > 0) if cfg.empty_frames == "skip" else np.arange(n)
    clouds = np.zeros((len(keep), layout.NUM_POINTS, 3))
    # An empty kept frame has no points to label: its padding is unknown part, no edge.
    body_label = np.full((len(keep), layout.NUM_POINTS), -1.0)
    boundary_label = np.zeros((len(keep), layout.NUM_POINTS))
    for i, k in enumerate(keep):
        if counts[k]:
            rows = layout.fix_points_index(int(counts[k]), g_fix)
            clouds[i] = crops[k]["points"][rows]
            body_label[i] = crops[k]["part"][rows]
            boundary_label[i] = crops[k]["boundary"][rows]
    frames = {
        "pose": pose[keep], "shape": np.tile(betas, (len(keep), 1)), "trans": trans[keep],
        "point_clouds": clouds, "points_num": np.minimum(counts[keep], layout.NUM_POINTS).astype(np.float64),
        "full_joints": ctx.body.full_joints(pose[keep], cfg.full_joints) if len(keep) else np.zeros((0, 24, 3)),
        "seq_id": np.full(len(keep), int(plan.name)), "frame_id": keep.astype(np.int64),
        "distance": distance[keep], "sensor_height": np.full(len(keep), mount.height),
        "body_label": body_label, "boundary_label": boundary_label,
    }
    if cfg.output.imu:
        acc, gyro = _imu(ctx, clip, subject, start + starts + offsets)
        frames["imu_acc"], frames["imu_gyro"] = acc[keep], gyro[keep]
    ragged = {
        "raw_points": [crops[k]["points"] for k in keep], "raw_ring": [crops[k]["ring"] for k in keep],
        "raw_column": [crops[k]["column"] for k in keep],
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
    if draw is not None:
        meta["sensor"] = draw.record(sensor)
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
