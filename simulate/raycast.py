"""Which rays a sensor fires, and casting them against a moving body.

Only the rays that can reach the body are generated: its axis-aligned box in
the lidar frame gives an azimuth/elevation box, widened by a margin that
covers beam-origin offsets and beam divergence, and for a spinning sensor each
beam's columns inside that box are found arithmetically (no full-frame array).

Rolling shutter: rays are grouped by firing time into bins short enough that
no vertex moves more than `motion_tolerance_m` within a bin; for each bin the
keyframed vertices are interpolated at the bin's mid time, the BVH is refit
and the bin's rays are cast.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from simulate.compiled import helper
from simulate.embree import INVALID_ID, Scene
from simulate.sensors import Sensor

_compiled = helper("max_step2", "keyframe_scan", "interpolate", "window", "spin_azimuth", "spin_rays")

TWO_PI = 2.0 * np.pi


@dataclasses.dataclass
class Rays:
    """Rays in the lidar frame (unit directions), with their sensor indices."""

    origins: np.ndarray       # (N,3)
    dirs: np.ndarray          # (N,3)
    beam: np.ndarray          # (N,) index into the beam table (0 for a pattern sensor)
    column: np.ndarray        # (N,) firing column, or ray index in the frame for a pattern
    time: np.ndarray          # (N,) seconds from frame start

    def __len__(self) -> int:
        return len(self.time)


def _directions(cos_az: np.ndarray, sin_az: np.ndarray, cos_el: np.ndarray, sin_el: np.ndarray) -> np.ndarray:
    out = np.empty((len(cos_az), 3))
    np.multiply(cos_el, cos_az, out=out[:, 0])
    np.multiply(cos_el, sin_az, out=out[:, 1])
    out[:, 2] = sin_el
    return out


def _spinning_rays(sensor: Sensor, beam: np.ndarray, column: np.ndarray) -> Rays:
    ba = sensor.beam_arrays
    if _compiled is not None and beam.dtype == np.int64 and column.dtype == np.int64:
        # The same steps in two compiled calls around numpy's cos and sin.
        n = len(beam)
        az, time = np.empty(n), np.empty(n)
        _compiled.spin_azimuth(beam, column, ba["beta"], ba["time_offset"], sensor.azimuth_step,
                               sensor.column_period, az, time)
        dirs, origins = np.empty((n, 3)), np.empty((n, 3))
        _compiled.spin_rays(beam, np.cos(az), np.sin(az), ba["cos_elevation"], ba["sin_elevation"],
                            ba["origin"], sensor.max_origin_radius != 0.0, dirs, origins)
        return Rays(origins, dirs, beam, column, time)
    time = column * sensor.column_period + ba["time_offset"][beam]
    az = ba["beta"][beam] - sensor.azimuth_step * column
    c, s = np.cos(az), np.sin(az)
    dirs = _directions(c, s, ba["cos_elevation"][beam], ba["sin_elevation"][beam])
    if sensor.max_origin_radius == 0.0:
        origins = np.zeros((len(beam), 3))
    else:
        # Beam origins turn with the head: Rz(azimuth) @ origin.
        o = ba["origin"][beam]
        origins = np.empty_like(o)
        origins[:, 0] = c * o[:, 0] - s * o[:, 1]
        origins[:, 1] = s * o[:, 0] + c * o[:, 1]
        origins[:, 2] = o[:, 2]
    return Rays(origins, dirs, beam, column, time)


def _pattern_rays(sensor: Sensor, frame_index: int, idx: np.ndarray | None = None) -> Rays:
    pat = sensor.pattern_rays
    n = sensor.pattern.rays_per_frame
    col = np.arange(n) if idx is None else idx
    rows = (frame_index * n + col) % len(pat)
    el, az = pat[rows, 1], pat[rows, 0]
    dirs = _directions(np.cos(az), np.sin(az), np.cos(el), np.sin(el))
    return Rays(np.zeros((len(col), 3)), dirs, np.zeros(len(col), np.int64), col,
                col / (n * sensor.rate_hz))


def frame_rays(sensor: Sensor, frame_index: int = 0) -> Rays:
    """Every ray of one frame (the brute-force reference and full-frame baseline)."""
    if sensor.kind == "pattern":
        return _pattern_rays(sensor, frame_index)
    nb = sensor.num_beams
    cols = _window_columns(sensor)
    beam = np.repeat(np.arange(nb), len(cols))
    column = np.tile(cols, nb)
    return _spinning_rays(sensor, beam, column)


def angular_box(lo, hi) -> tuple[float, float, float, float]:
    """Azimuth interval [a0, a1] (a1 - a0 < pi) and elevation interval [e0, e1]
    covering an axis-aligned box [lo, hi] seen from the origin.

    a0 = a1 = nan when the box surrounds the z axis (every azimuth).
    """
    x0, y0, z0 = (float(c) for c in lo)
    x1, y1, z1 = (float(c) for c in hi)
    # Nearest and farthest horizontal distances from the z axis to the box's xy rectangle.
    rho_min = math.hypot(max(x0, 0.0, -x1), max(y0, 0.0, -y1))
    rho_max = math.hypot(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))
    e1 = math.atan2(z1, rho_min if z1 > 0 else rho_max)
    e0 = math.atan2(z0, rho_min if z0 < 0 else rho_max)
    if rho_min == 0.0:
        return math.nan, math.nan, e0, e1
    centre = math.atan2(0.5 * (y0 + y1), 0.5 * (x0 + x1))
    rel = [(math.atan2(y, x) - centre + math.pi) % TWO_PI - math.pi
           for x, y in ((x0, y0), (x1, y0), (x0, y1), (x1, y1))]
    return centre + min(rel), centre + max(rel), e0, e1


def _box_margin(sensor: Sensor, lo, hi, extra: float) -> float:
    """Angular margin (rad): beam origins sit off the lidar axis, so a ray can
    reach a point whose direction from the lidar origin differs by up to
    asin(|origin| / distance). `extra` adds beam divergence."""
    nearest = math.sqrt(sum(max(l, 0.0, -h) ** 2 for l, h in zip(lo, hi)))
    r0 = sensor.max_origin_radius
    if nearest <= r0 * 1.01 + 1e-9:
        return math.pi
    return math.asin(min(1.0, r0 / nearest)) + extra + 1e-6


def culled_rays(sensor: Sensor, lo, hi, frame_index: int = 0, extra_margin: float = 0.0) -> Rays:
    """The rays of one frame that can hit anything inside the lidar-frame box [lo, hi]."""
    # Python floats: the scalar maths below costs ~10x more on numpy scalars.
    lo, hi = np.asarray(lo, np.float64).tolist(), np.asarray(hi, np.float64).tolist()
    margin = _box_margin(sensor, lo, hi, extra_margin)
    a0, a1, e0, e1 = angular_box(lo, hi)
    e0, e1 = e0 - margin, e1 + margin
    # Below a turn minus one column step, the wrap candidates below give disjoint column runs.
    full_az = math.isnan(a0) or margin >= math.pi / 2 or (a1 - a0) + 2 * margin >= 0.9 * TWO_PI
    if sensor.kind == "pattern":
        pat = sensor.pattern_rays
        n = sensor.pattern.rays_per_frame
        rows = (frame_index * n + np.arange(n)) % len(pat)
        el = pat[rows, 1]
        keep = (el >= e0) & (el <= e1)
        if not full_az:
            centre = 0.5 * (a0 + a1)
            half = 0.5 * (a1 - a0) + margin
            keep &= np.abs((pat[rows, 0] - centre + math.pi) % TWO_PI - math.pi) <= half
        return _pattern_rays(sensor, frame_index, keep.nonzero()[0])

    ba = sensor.beam_arrays
    el = ba["elevation"]
    step = sensor.azimuth_step
    lo_a, hi_a = a0 - margin, a1 + margin
    if step < 0:
        lo_a, hi_a = hi_a, lo_a
    if _compiled is not None and not full_az:
        found = np.frombuffer(_compiled.window(el, ba["beta"], e0, e1, 0.5 * (a0 + a1), lo_a, hi_a, step,
                                               sensor.column_ranges), np.int64).reshape(2, -1)
        return _spinning_rays(sensor, found[0], found[1])
    beams = ((el >= e0) & (el <= e1)).nonzero()[0]
    if full_az or len(beams) == 0:
        cols = _window_columns(sensor)
        return _spinning_rays(sensor, np.repeat(beams, len(cols)), np.tile(cols, len(beams)))
    # alpha(b, c) = beta_b - step * c; find c with alpha in [a0 - m, a1 + m] modulo 2 pi
    # (simulate/_cast.c's window does the same in one call).
    beta = ba["beta"][beams][:, None]
    # Candidate wraps k: alpha = target + 2 pi k for targets within one turn of beta.
    k = _WRAPS + np.floor((beta - 0.5 * (a0 + a1)) / TWO_PI)
    shift = beta - TWO_PI * k
    # Each run of the column window (two where it wraps past column 0) clamps the
    # candidate columns on its own.
    beam_runs, col_runs = [], []
    for lo_c, hi_c in sensor.column_ranges:
        c_first = np.maximum(np.ceil((shift - hi_a) / step), lo_c)
        c_last = np.minimum(np.floor((shift - lo_a) / step), hi_c)
        counts = np.maximum(c_last - c_first + 1, 0).astype(np.int64).ravel()
        total = int(counts.sum())
        beam_runs.append(np.repeat(np.repeat(beams, _WRAPS.shape[1]), counts))
        starts = np.repeat(c_first.ravel().astype(np.int64) - (np.cumsum(counts) - counts), counts)
        col_runs.append(starts + np.arange(total))
    if len(col_runs) == 1:
        return _spinning_rays(sensor, beam_runs[0], col_runs[0])
    return _spinning_rays(sensor, np.concatenate(beam_runs), np.concatenate(col_runs))


def _window_columns(sensor: Sensor) -> np.ndarray:
    """The columns that fire, in firing order."""
    return np.concatenate([np.arange(lo, hi + 1) for lo, hi in sensor.column_ranges])


_WRAPS = np.arange(-2, 3, dtype=np.float64)[None, :]


@dataclasses.dataclass
class Hits:
    """First hits along rays: distance from the ray origin (inf = miss),
    geometry id and triangle id."""

    dist: np.ndarray
    geom: np.ndarray
    prim: np.ndarray


def time_bins(times: np.ndarray, max_speed: float, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Group firing times so that a point moving at `max_speed` moves at most
    `tolerance` between a bin's mid time and any ray in it.

    Returns (bin index per ray, mid time per bin).
    """
    if len(times) == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    t0, t1 = float(times.min()), float(times.max())
    if max_speed <= 0 or (t1 - t0) * max_speed <= 2 * tolerance:
        return np.zeros(len(times), np.int64), np.array([0.5 * (t0 + t1)])
    width = 2 * tolerance / max_speed
    idx = np.minimum(((times - t0) / width).astype(np.int64), int((t1 - t0) / width))
    used, inverse = np.unique(idx, return_inverse=True)
    # Mid time of each bin's actual rays keeps the worst-case error within tolerance.
    tmin = np.full(len(used), np.inf)
    tmax = np.full(len(used), -np.inf)
    np.minimum.at(tmin, inverse, times)
    np.maximum.at(tmax, inverse, times)
    return inverse, 0.5 * (tmin + tmax)


class Keyframes:
    """Body vertices (K,V,3) at increasing times (K,), linear in between and held
    outside their range."""

    def __init__(self, vertices: np.ndarray, times: np.ndarray):
        self.vertices = vertices
        self.times = times
        self._deltas: np.ndarray | None = None
        # What box and speed_bound read, from one compiled pass over the keyframes. Where it
        # runs, interpolate and refine work from the keyframes too, and the (K-1, V, 3)
        # deltas are never made. With the coarse speed bound, this pass and the vertex
        # buffer's write took 53-58 instead of 81-89 us of a frame (two keyframes of the
        # free body, caches cold as after the frame's other work).
        self._box: np.ndarray | None = None
        self._steps: list[float] | None = None
        self._compiled = (_compiled is not None and vertices.dtype == np.float32 and vertices.ndim == 3
                          and vertices.flags.c_contiguous and vertices.shape[1] != 0)
        if self._compiled:
            self._box = np.empty((2, 3), np.float32)
            self._steps = _compiled.keyframe_scan(vertices, self._box)

    @property
    def deltas(self) -> np.ndarray:
        """(K-1, V, 3) differences of consecutive keyframes (made on first use)."""
        if self._deltas is None:
            self._deltas = self.vertices[1:] - self.vertices[:-1]
        return self._deltas

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,): the per-coordinate min and max over every keyframe, not finite
        somewhere where any vertex is not."""
        if self._box is not None:
            return self._box[0], self._box[1]
        # Reducing an (N,3) array along axis 0 is ~50x slower in numpy than over rows.
        cols = np.ascontiguousarray(self.vertices.reshape(-1, 3).T)
        return cols.min(axis=1), cols.max(axis=1)

    def segment(self, t: float) -> tuple[int, float]:
        """(j, w): the vertices at t are vertices[j] + w * deltas[j]."""
        k = len(self.times)
        if k == 1 or t <= self.times[0]:
            return 0, 0.0
        if t >= self.times[-1]:
            return k - 2, 1.0
        j = int(np.searchsorted(self.times, t, side="right")) - 1
        return j, float((t - self.times[j]) / (self.times[j + 1] - self.times[j]))

    def at(self, j: int, w: float, index=slice(None)) -> np.ndarray:
        """Vertices (or vertices[index]) at segment j, weight w, computed as `write` does
        (in the keyframes' dtype), so they match the triangles Embree sees."""
        if w == 0.0:
            return self.vertices[j][index]
        return self.vertices[j][index] + w * self.deltas[j][index]

    def write(self, j: int, w: float, out: np.ndarray) -> None:
        """Vertices at (j, w) written into `out` (any float dtype) without temporaries."""
        if w == 0.0:
            out[:] = self.vertices[j]
        elif self._compiled and out.dtype == np.float32 and out.flags.c_contiguous:
            _compiled.interpolate(self.vertices[j], self.vertices[j + 1], w, out)
        else:
            np.multiply(self.deltas[j], w, out=out, casting="same_kind")
            out += self.vertices[j]

    def max_speed(self) -> float:
        """An upper bound on any vertex's speed (m/s)."""
        if len(self.vertices) < 2:
            return 0.0
        d = self.deltas.reshape(len(self.deltas), -1, 3)
        # Largest displacement per segment; a matrix-vector product sums the squares fastest.
        step = np.sqrt(((d * d) @ np.ones(3, d.dtype)).max(axis=1))
        # Headroom for the rounding of a float32 sum of squares.
        return float((step / (self.times[1:] - self.times[:-1])).max()) * (1.0 + 1e-5)

    def speed_bound(self, tight: bool = False) -> float:
        """At least `max_speed()`, from compiled passes where built: by default the coarse
        bound the keyframe pass gave (at most sqrt(3) times the exact speed), with `tight`
        the exact float64 sums (within 1e-6 of max_speed's float32 ones; 1e-4 of headroom
        covers them)."""
        if _compiled is None or len(self.vertices) < 2:
            return self.max_speed()
        if tight or self._steps is None:
            top = _compiled.keyframe_steps(self.vertices) if self._compiled else _compiled.max_step2(self.deltas)
        else:
            top = self._steps
        headroom = (1.0 + 1e-5) * (1.0 + 1e-4)
        if len(top) == 1:       # two keyframes, a scanned frame's
            return math.sqrt(top[0]) / float(self.times[1] - self.times[0]) * headroom
        dt = np.diff(self.times).tolist()
        speeds = [math.sqrt(q) / t for q, t in zip(top, dt)]
        # max() would pass over a NaN (a non-finite vertex), which must not read as slow.
        fastest = math.nan if any(map(math.isnan, speeds)) else max(speeds)
        return fastest * headroom


def cast_rolling(scene: Scene, movers: list[tuple[int, Keyframes]], origins: np.ndarray, dirs: np.ndarray,
                 times: np.ndarray, tnear: float, tfar: float,
                 tolerance: float) -> tuple[Hits, np.ndarray, np.ndarray]:
    """Cast world-frame rays with every moving mesh (geometry id, keyframes) at
    each ray's firing time.

    Returns the hits, the time bin of each ray and each bin's cast time.
    """
    # An upper bound on the speed settles the usual case, the whole frame in one bin, as
    # time_bins would (the coarse bound alone, mostly); otherwise time_bins needs the exact speed.
    t0, t1 = (float(times.min()), float(times.max())) if len(times) else (0.0, math.inf)
    span = t1 - t0
    if span * max(k.speed_bound() for _, k in movers) <= 2 * tolerance \
            or span * max(k.speed_bound(tight=True) for _, k in movers) <= 2 * tolerance:
        bins, mids = np.zeros(len(times), np.int64), np.array([0.5 * (t0 + t1)])
    else:
        bins, mids = time_bins(times, max(k.max_speed() for _, k in movers), tolerance)
    if len(mids) == 1:      # the usual case: the whole frame cast at one time
        _pose(scene, movers, mids[0])
        d, g, p = scene.intersect(origins, dirs, tnear, tfar)
        return Hits(d.astype(np.float64), g, p), bins, mids
    n = len(times)
    dist = np.full(n, np.inf)
    geom = np.full(n, INVALID_ID, dtype=np.uint32)
    prim = np.zeros(n, dtype=np.uint32)
    for b, t in enumerate(mids):
        _pose(scene, movers, t)
        sel = (bins == b).nonzero()[0]
        dist[sel], geom[sel], prim[sel] = scene.intersect(origins[sel], dirs[sel], tnear, tfar)
    return Hits(dist, geom, prim), bins, mids


def _pose(scene: Scene, movers: list[tuple[int, Keyframes]], t: float) -> None:
    """Every moving mesh at time t in the scene (refit at the next query)."""
    for gid, keys in movers:
        keys.write(*keys.segment(t), out=scene.vertex_buffer(gid))
        scene.vertices_changed(gid)
