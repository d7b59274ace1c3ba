"""LiDAR sensor descriptions: beam tables, timing, range limits, noise defaults.

    sensor = load_sensor("ouster-os1-128")          # a preset in configs/sensors/
    sensor = load_sensor("my_unit.json")            # Ouster metadata (legacy flat or nested)
    sensor = load_sensor("64e_utexas.yaml")         # Velodyne calibration (ros-drivers format)
    sensor = load_sensor("my_sensor.yaml")          # our own sensor YAML (what presets are)

Beam geometry is held in the *lidar frame* (the vendor's measurement frame);
`lidar_to_sensor` maps it to the sensor frame (x forward, y left, z up).

A spinning sensor fires column c (0..columns-1) at time c * column_period_s;
beam b fires `time_offset_s[b]` later, at lidar-frame azimuth

    alpha(b, c) = start_azimuth_deg - spin * 360 * rate_hz * t(b, c) + azimuth_offset_deg[b]

(spin = +1 for clockwise seen from above, the direction of Ouster and Velodyne
heads), at elevation `elevation_deg[b]`, from the beam origin
Rz(alpha) @ origin_m[b]. The reported range is the distance from that origin
plus `range_offset_m[b]` (Ouster measures from the lidar axis).

- Ouster (reference/sensors.md 2.2): theta_enc = 2 pi - 2 pi c / W and
  theta_az = -beam_azimuth_angles, so start_azimuth_deg = 360 and
  azimuth_offset_deg = -beam_azimuth_angles; the beam origin sits
  lidar_origin_to_beam_origin_mm out along the encoder direction.
- Velodyne (2.1-1.3): the driver's rotation angle is phi = block azimuth -
  rot_correction and ROS x = y_vel, y = -x_vel, so alpha = -phi and
  azimuth_offset_deg = rot_correction; vert/horiz offset corrections give the
  beam origin; each laser's firing delay turns the head a little further.

A pattern sensor (Livox) fires `rays_per_frame` rays per frame from a stored
(azimuth, elevation) sequence, consumed cyclically, one every
1 / (rays_per_frame * rate_hz) seconds.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal, Optional

import numpy as np
import yaml

from common.atomic import write_text
from common.config import ConfigError, from_dict, load_yaml, rng, to_dict
from common.errors import InputError
from simulate.noise import IntensityConfig, NoiseConfig

PRESET_DIR = Path(__file__).resolve().parent.parent / "configs" / "sensors"
# The (columns, rate_hz) modes Ouster firmware offers: 512/1024/2048 x 10/20 Hz within
# columns * Hz <= 20480 (reference/sensors.md 2.3), and 4096 x 5 Hz on select units
# (ouster-sdk's lidar_mode enum). Any other pair is not a sensor that exists.
OUSTER_MODES = ((512, 10.0), (512, 20.0), (1024, 10.0), (1024, 20.0), (2048, 10.0), (4096, 5.0))
# Rays one frame may cast: real sensors stay near 10^6 (VLS-128 at 5 Hz); far beyond,
# a typo would only be found when the frame's arrays exhaust memory.
MAX_RAYS_PER_FRAME = 10_000_000
_IDENTITY = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class BeamTable:
    """Per-beam geometry, in the sensor's native (laser id / row) order."""

    elevation_deg: list[float] = field(metadata=rng(-90.0, 90.0))
    azimuth_offset_deg: list[float] = field(metadata=rng(-360.0, 360.0))
    time_offset_s: Optional[list[float]] = field(default=None, metadata=rng(0.0, 1.0))
    # Beam origin in the beam's rotating frame (x along the beam azimuth), metres.
    origin_m: Optional[list[tuple[float, float, float]]] = None
    range_offset_m: Optional[list[float]] = None

    def validate(self) -> None:
        n = len(self.elevation_deg)
        if n == 0:
            raise ConfigError("beams.elevation_deg: expected at least one beam")
        for name in ("azimuth_offset_deg", "time_offset_s", "origin_m", "range_offset_m"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ConfigError(f"beams.{name}: expected {n} entries (one per beam), got {len(value)}")


@dataclasses.dataclass(frozen=True)
class PatternConfig:
    """A stored non-repetitive scan pattern (Livox)."""

    # (N,2) float32 .npy of [azimuth_rad, elevation_rad], relative to the sensor YAML.
    file: str
    rays_per_frame: int = field(metadata=rng(1, MAX_RAYS_PER_FRAME))


@dataclasses.dataclass(frozen=True)
class Sensor:
    """One LiDAR: geometry, timing, range limits and noise defaults."""

    name: str
    kind: Literal["spinning", "pattern"]
    rate_hz: float = field(metadata=rng(0.0, 100.0, lo_open=True))
    min_range_m: float = field(metadata=rng(0.0, None))
    max_range_m: float = field(metadata=rng(0.0, None, lo_open=True))
    range_resolution_m: float = field(default=0.0, metadata=rng(0.0, 1.0))
    columns: int = field(default=0, metadata=rng(0, None))
    column_period_s: Optional[float] = field(default=None, metadata=rng(0.0, 1.0, lo_open=True))
    start_azimuth_deg: float = 180.0
    spin: Literal["cw", "ccw"] = "cw"
    # Inclusive range of columns that return data (Ouster azimuth window).
    column_window: Optional[tuple[int, int]] = None
    beams: Optional[BeamTable] = None
    pattern: Optional[PatternConfig] = None
    lidar_to_sensor: tuple[float, ...] = _IDENTITY
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    intensity: IntensityConfig = field(default_factory=IntensityConfig)
    source: str = ""
    notes: str = ""

    def validate(self) -> None:
        if self.max_range_m <= self.min_range_m:
            raise ConfigError(f"max_range_m: {self.max_range_m} must exceed min_range_m {self.min_range_m}")
        if len(self.lidar_to_sensor) != 16:
            raise ConfigError("lidar_to_sensor: expected 16 numbers (a row-major 4x4 matrix)")
        m = np.asarray(self.lidar_to_sensor, float).reshape(4, 4)
        if not np.allclose(m[3], [0, 0, 0, 1]) or not np.allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-6):
            raise ConfigError("lidar_to_sensor: expected a rigid transform (rotation and translation)")
        if self.kind == "spinning":
            if self.beams is None or self.columns < 1:
                raise ConfigError("a spinning sensor needs 'beams' and 'columns' >= 1")
            if self.columns * self.num_beams > MAX_RAYS_PER_FRAME:
                raise ConfigError(f"columns: {self.columns} columns x {self.num_beams} beams is more than "
                                  f"{MAX_RAYS_PER_FRAME:,} rays per frame")
            if self.pattern is not None:
                raise ConfigError("pattern: only for kind 'pattern'")
            if self.columns * self.column_period > 1.0 / self.rate_hz * (1 + 1e-9):
                raise ConfigError(f"columns: {self.columns} columns of {self.column_period:.6g} s do not fit "
                                  f"in one {1.0 / self.rate_hz:.6g} s frame at rate_hz {self.rate_hz}")
            if self.column_window is not None:
                lo, hi = self.column_window
                if not 0 <= lo <= hi < self.columns:
                    raise ConfigError(f"column_window: expected 0 <= first <= last < {self.columns}")
        else:
            if self.pattern is None:
                raise ConfigError("a pattern sensor needs 'pattern'")
            if self.beams is not None:
                raise ConfigError("beams: only for kind 'spinning'")

    # Derived arrays (not part of the YAML).
    @property
    def column_period(self) -> float:
        return self.column_period_s if self.column_period_s is not None else 1.0 / (self.columns * self.rate_hz)

    @property
    def frame_period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def num_beams(self) -> int:
        return len(self.beams.elevation_deg) if self.beams is not None else 1

    @cached_property
    def lidar_to_sensor_matrix(self) -> np.ndarray:
        return np.asarray(self.lidar_to_sensor, dtype=np.float64).reshape(4, 4)

    @cached_property
    def beam_arrays(self) -> dict[str, np.ndarray]:
        """Per-beam numpy arrays: elevation/azimuth (rad), time offset, origin, range
        offset, ring, and `beta`, the beam's azimuth (rad) when column 0 would fire it."""
        b = self.beams
        n = len(b.elevation_deg)
        el = np.deg2rad(np.asarray(b.elevation_deg, dtype=np.float64))
        az = np.deg2rad(np.asarray(b.azimuth_offset_deg, dtype=np.float64))
        tau = np.zeros(n) if b.time_offset_s is None else np.asarray(b.time_offset_s, float)
        return {
            "elevation": el,
            "cos_elevation": np.cos(el),
            "sin_elevation": np.sin(el),
            "azimuth_offset": az,
            "time_offset": tau,
            "beta": np.deg2rad(self.start_azimuth_deg) + az - self.spin_sign * 2 * np.pi * self.rate_hz * tau,
            "origin": np.zeros((n, 3)) if b.origin_m is None else np.asarray(b.origin_m, float).reshape(n, 3),
            "range_offset": np.zeros(n) if b.range_offset_m is None else np.asarray(b.range_offset_m, float),
            # Ring = row of the range image: 0 is the highest beam.
            "ring": np.argsort(np.argsort(-el, kind="stable"), kind="stable"),
        }

    @property
    def spin_sign(self) -> float:
        return 1.0 if self.spin == "cw" else -1.0

    @property
    def azimuth_step(self) -> float:
        """Azimuth decrease (rad) from one column to the next."""
        return self.spin_sign * 2 * np.pi * self.rate_hz * self.column_period

    @cached_property
    def max_origin_radius(self) -> float:
        """Largest distance of a beam origin from the lidar axis origin (m)."""
        if self.kind != "spinning" or self.beams.origin_m is None:
            return 0.0
        return float(np.linalg.norm(self.beam_arrays["origin"], axis=1).max())

    @cached_property
    def pattern_rays(self) -> np.ndarray:
        """The stored Livox pattern (N,2) [azimuth, elevation] in radians."""
        path = Path(self.pattern.file)
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: cannot read the scan pattern ({exc})") from None
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
            raise InputError(f"{path}: expected a finite (N, 2) array of [azimuth_rad, elevation_rad], "
                             f"got shape {arr.shape}")
        return arr.astype(np.float64)


# --------------------------------------------------------------------------- loading

def available_presets() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def sensor_path(source: str | Path) -> Path:
    """The file a sensor source names: the path itself, or, for a bare name with no
    such file, the preset of that name."""
    path = Path(source)
    if not path.suffix and not path.exists():
        preset = PRESET_DIR / f"{source}.yaml"
        if not preset.is_file():
            raise InputError(f"unknown sensor '{source}': expected a preset name "
                             f"({', '.join(available_presets())}) or a path to a sensor file")
        return preset
    if not path.is_file():
        raise InputError(f"{path}: sensor file not found")
    return path


def sensor_input_files(source: str | Path, overrides: dict[str, Any] | None = None) -> list[Path]:
    """Every file `load_sensor(source, overrides)` reads: the sensor file and, for a
    pattern sensor, the pattern `.npy` it names (what a digest of the inputs must cover)."""
    sensor = load_sensor(source, overrides)
    files = [sensor_path(source)]
    if sensor.pattern is not None:
        files.append(Path(sensor.pattern.file))
    return files


def load_sensor(source: str | Path, overrides: dict[str, Any] | None = None) -> Sensor:
    """A sensor from a preset name, an Ouster metadata JSON, a Velodyne calibration
    YAML or our own sensor YAML. `overrides` are dotted keys set on top
    (e.g. {"noise.range_sigma_m": 0.01})."""
    path = sensor_path(source)
    if path.suffix.lower() == ".json":
        data = ouster_sensor_dict(_read_json(path), path)
    elif path.suffix.lower() in (".yaml", ".yml"):
        raw = load_yaml(path)
        if isinstance(raw, dict) and "lasers" in raw:
            # The rate sets the number of firing cycles (columns) per frame.
            rate = (overrides or {}).get("rate_hz", 10.0)
            if not isinstance(rate, (int, float)) or isinstance(rate, bool) or not 0 < rate <= 100:
                raise InputError(f"rate_hz: expected a rate in (0, 100] Hz, got {rate!r}")
            data = velodyne_sensor_dict(raw, path, rate_hz=float(rate))
        elif isinstance(raw, dict):
            data = raw
        else:
            raise InputError(f"{path}: expected a mapping (our sensor YAML or a Velodyne calibration)")
    else:
        raise InputError(f"{path}: unknown sensor file type; expected .json (Ouster) or .yaml")
    data = _apply_overrides(data, overrides)
    # Optional sections are checked on their own first: a failed Optional[...] match
    # would otherwise hide which key inside them is wrong.
    for key, cls in (("beams", BeamTable), ("pattern", PatternConfig)):
        if isinstance(data.get(key), dict):
            from_dict(cls, data[key], source=str(path), prefix=key)
    sensor = from_dict(Sensor, data, source=str(path))
    if _is_ouster(sensor.name):
        _check_ouster_mode(sensor.columns, sensor.rate_hz, f"{path}: columns {sensor.columns} at rate_hz "
                                                           f"{sensor.rate_hz:g} ({sensor.name})")
    if sensor.pattern is not None and not Path(sensor.pattern.file).is_absolute():
        resolved = dataclasses.replace(sensor.pattern, file=str(path.parent / sensor.pattern.file))
        sensor = dataclasses.replace(sensor, pattern=resolved)
    return sensor


def save_sensor(sensor: Sensor, path: str | Path) -> None:
    """Write `sensor` as our sensor YAML (lists in flow style, one per line)."""
    data = to_dict(sensor)

    class _Dumper(yaml.SafeDumper):
        pass

    def _seq(dumper, seq):
        flow = all(not isinstance(v, (list, dict, tuple)) for v in seq) or len(seq) <= 3
        return dumper.represent_sequence("tag:yaml.org,2002:seq", seq, flow_style=flow)

    _Dumper.add_representer(list, _seq)
    _Dumper.add_representer(tuple, _seq)
    write_text(path, yaml.dump(data, Dumper=_Dumper, sort_keys=False, width=100))


def _apply_overrides(data: dict, overrides: dict[str, Any] | None) -> dict:
    data = dict(data)
    for dotted, value in (overrides or {}).items():
        node = data
        parts = dotted.split(".")
        for p in parts[:-1]:
            child = node.get(p)
            child = dict(child) if isinstance(child, dict) else {}
            node[p] = child
            node = child
        node[parts[-1]] = value
    return data


def _read_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None


def _is_number(v: Any) -> bool:
    """A finite int or float (YAML/JSON strings and booleans are refused, not converted)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _number_list(value: Any, where: str, n: int | None = None) -> list[float]:
    ok = isinstance(value, list) and all(_is_number(v) for v in value)
    if not ok or (n is not None and len(value) != n):
        size = f"{n} " if n is not None else ""
        raise InputError(f"{where}: expected a list of {size}finite numbers")
    return [float(v) for v in value]


# --------------------------------------------------------------------------- Ouster

def _ouster_lookup(meta: dict, key: str, sections: tuple[str, ...]) -> Any:
    if key in meta:
        return meta[key]
    for s in sections:
        if isinstance(meta.get(s), dict) and key in meta[s]:
            return meta[s][key]
    return None


def ouster_sensor_dict(meta: Any, path: Path) -> dict:
    """Our sensor dict from Ouster metadata, legacy flat (fw 2.x) or nested (fw 2.1+/3.x)."""
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected an Ouster metadata object at the top level")

    def get(key: str, *sections: str, required: bool = True) -> Any:
        value = _ouster_lookup(meta, key, sections)
        if value is None and required:
            raise InputError(f"{path}: missing '{key}' (looked at the top level and in "
                             f"{', '.join(sections)}); is this an Ouster metadata JSON?")
        return value

    alt = _number_list(get("beam_altitude_angles", "beam_intrinsics"), f"{path}: beam_altitude_angles")
    n = len(alt)
    if n == 0:
        raise InputError(f"{path}: beam_altitude_angles is empty")
    az = _number_list(get("beam_azimuth_angles", "beam_intrinsics"), f"{path}: beam_azimuth_angles", n)
    n_x_mm = get("lidar_origin_to_beam_origin_mm", "beam_intrinsics")
    if not _is_number(n_x_mm):
        raise InputError(f"{path}: lidar_origin_to_beam_origin_mm: expected a finite number, got {n_x_mm!r}")
    n_z_mm = 0.0
    b2l = get("beam_to_lidar_transform", "beam_intrinsics", required=False)
    if b2l is not None:
        b2l = _number_list(b2l, f"{path}: beam_to_lidar_transform", 16)
        n_x_mm, n_z_mm = b2l[3], b2l[11]
    l2s = _number_list(get("lidar_to_sensor_transform", "lidar_intrinsics"),
                       f"{path}: lidar_to_sensor_transform", 16)
    l2s = [v * (0.001 if i in (3, 7, 11) else 1.0) for i, v in enumerate(l2s)]
    mode = get("lidar_mode", "config_params")
    try:
        cols_s, rate_s = str(mode).lower().split("x")
        columns, rate = int(cols_s), float(rate_s)
    except ValueError:
        raise InputError(f"{path}: lidar_mode: expected '<columns>x<rate>' like '1024x10', got {mode!r}") from None
    _check_ouster_mode(columns, rate, f"{path}: lidar_mode {mode!r}")
    fmt = get("data_format", required=False) or get("lidar_data_format", required=False) or {}
    if not isinstance(fmt, dict):
        raise InputError(f"{path}: data_format: expected an object")
    if "columns_per_frame" in fmt and fmt["columns_per_frame"] != columns:
        raise InputError(f"{path}: columns_per_frame {fmt['columns_per_frame']!r} disagrees with "
                         f"lidar_mode {mode!r}")
    if "pixels_per_column" in fmt and fmt["pixels_per_column"] != n:
        raise InputError(f"{path}: pixels_per_column {fmt['pixels_per_column']!r} but {n} beam angles")
    window = fmt.get("column_window")
    if window is not None:
        window = _number_list(window, f"{path}: column_window", 2)
        if any(v != int(v) for v in window):
            raise InputError(f"{path}: column_window: expected two integer column indices, got {window}")
        window = [int(v) for v in window]
    prod = get("prod_line", "sensor_info", required=False) or "ouster"
    if not isinstance(prod, str):
        raise InputError(f"{path}: prod_line: expected a string, got {prod!r}")
    n_x, n_z = float(n_x_mm) * 1e-3, float(n_z_mm) * 1e-3
    d = math.hypot(n_x, n_z) if n_z != 0 else n_x
    off = [-a for a in az]
    origin = [(round(n_x * math.cos(math.radians(o)), 12), round(-n_x * math.sin(math.radians(o)), 12), n_z)
              for o in off]
    range_m = _OUSTER_RANGE.get(_ouster_family(str(prod)), (0.3, 120.0))
    return {
        "name": str(prod),
        "kind": "spinning",
        "rate_hz": rate,
        "columns": columns,
        "min_range_m": range_m[0],
        "max_range_m": range_m[1],
        "range_resolution_m": 0.001,
        "start_azimuth_deg": 360.0,
        "spin": "cw",
        "column_window": window if window and window != [0, columns - 1] else None,
        "beams": {"elevation_deg": alt, "azimuth_offset_deg": off,
                  "origin_m": [list(o) for o in origin], "range_offset_m": [d] * n},
        "lidar_to_sensor": l2s,
        "noise": {"range_sigma_m": 0.03, "detect_range_m": range_m[1] / 2},
        "source": str(path),
    }


def _is_ouster(name: str) -> bool:
    """Our presets are named ouster-*, metadata files give prod_line OS-1-64, OS-0-128, ..."""
    n = name.lower().replace("-", "").replace("_", "")
    return n.startswith(("ouster", "os0", "os1", "os2", "osdome"))


def _check_ouster_mode(columns: int, rate_hz: float, where: str) -> None:
    if (columns, rate_hz) not in OUSTER_MODES:
        modes = ", ".join(f"{c}x{r:g}" for c, r in OUSTER_MODES)
        raise InputError(f"{where}: not an Ouster lidar mode; expected one of {modes}")


def _ouster_family(prod_line: str) -> str:
    p = prod_line.upper().replace("-", "")
    return next((f for f in ("OS0", "OS1", "OS2") if p.startswith(f)), "OS1")


# OS1 minimum range from reference/sensors.md 5; maxima from the datasheets
# (not in the reference docs; [unverified]).
_OUSTER_RANGE = {"OS0": (0.3, 50.0), "OS1": (0.3, 120.0), "OS2": (0.3, 240.0)}


# --------------------------------------------------------------------------- Velodyne

@dataclasses.dataclass(frozen=True)
class _VelodyneTiming:
    model: str
    cycle_s: float          # one firing sequence (one column)
    step_s: float           # delay between consecutive firing groups
    group: int              # lasers fired together
    max_range_m: float
    min_range_m: float

    def offsets(self, n: int) -> list[float]:
        if self.model == "VLS-128":
            # rawdata.cc: firing_order = laser / 8, plus one maintenance slot after the first 64.
            return [round(self.step_s * (i // 8 + i // 64), 12) for i in range(n)]
        return [round(self.step_s * (i // self.group), 12) for i in range(n)]


# reference/sensors.md 1.3 (ros-drivers/velodyne rawdata.cc/rawdata.h). The HDL-64E has no
# published timing table: its 48 us cycle is 1 / 20833 Hz per channel (HELIOS++), matching
# BlenSor's 0.1728 deg per cycle at 10 Hz; its lasers are treated as firing together [unverified].
_VELODYNE = {
    "VLP-16": _VelodyneTiming("VLP-16", 55.296e-6, 2.304e-6, 1, 100.0, 0.09144),
    "VLP-32C": _VelodyneTiming("VLP-32C", 55.296e-6, 2.304e-6, 2, 200.0, 0.4),
    "HDL-32E": _VelodyneTiming("HDL-32E", 46.080e-6, 1.152e-6, 2, 100.0, 0.4),
    "VLS-128": _VelodyneTiming("VLS-128", 53.3e-6, 2.665e-6, 8, 245.0, 0.4),
    "HDL-64E": _VelodyneTiming("HDL-64E", 48.0e-6, 0.0, 64, 120.0, 0.9144),
}


def _velodyne_model(num: int, resolution: float, path: Path) -> _VelodyneTiming:
    if num == 16:
        return _VELODYNE["VLP-16"]
    if num == 32:
        return _VELODYNE["VLP-32C" if resolution >= 0.004 else "HDL-32E"]
    if num == 64:
        return _VELODYNE["HDL-64E"]
    if num == 128:
        return _VELODYNE["VLS-128"]
    raise InputError(f"{path}: {num} lasers; expected a Velodyne with 16, 32, 64 or 128 lasers")


_MAX_VELODYNE_OFFSET_M = 1.0


def velodyne_sensor_dict(cal: dict, path: Path, rate_hz: float = 10.0) -> dict:
    """Our sensor dict from a ros-drivers/velodyne calibration YAML.

    The model (and its firing timing) is inferred from the laser count; 32 lasers
    with a 4 mm distance resolution are a VLP-32C, otherwise an HDL-32E.
    """
    lasers = cal.get("lasers")
    if not isinstance(lasers, list) or not lasers:
        raise InputError(f"{path}: lasers: expected a non-empty list of laser entries")
    num = cal.get("num_lasers", len(lasers))
    if not isinstance(num, int) or isinstance(num, bool):
        raise InputError(f"{path}: num_lasers: expected an integer, got {num!r}")
    if num != len(lasers):
        raise InputError(f"{path}: num_lasers is {num} but {len(lasers)} laser entries are listed")
    res = cal.get("distance_resolution", 0.002)
    if not isinstance(res, (int, float)) or isinstance(res, bool) or not 0 < res < 1:
        raise InputError(f"{path}: distance_resolution: expected a number in (0, 1) metres")
    entries: dict[int, dict] = {}
    for i, las in enumerate(lasers):
        if not isinstance(las, dict):
            raise InputError(f"{path}: lasers[{i}]: expected a mapping")
        for key in ("laser_id", "vert_correction", "rot_correction"):
            v = las.get(key)
            if not _is_number(v):
                raise InputError(f"{path}: lasers[{i}].{key}: expected a number, got {v!r}")
        # The driver treats a missing (or null) offset as 0; the offsets are centimetres.
        for key in ("vert_offset_correction", "horiz_offset_correction"):
            v = las.get(key)
            if v is not None and not (_is_number(v) and abs(v) <= _MAX_VELODYNE_OFFSET_M):
                raise InputError(f"{path}: lasers[{i}].{key}: expected a number of metres within "
                                 f"+-{_MAX_VELODYNE_OFFSET_M:g}, got {v!r}")
        if las["laser_id"] != int(las["laser_id"]):
            raise InputError(f"{path}: lasers[{i}].laser_id: expected an integer, got {las['laser_id']!r}")
        lid = int(las["laser_id"])
        if lid in entries or not 0 <= lid < num:
            raise InputError(f"{path}: lasers[{i}].laser_id {lid}: expected unique ids 0..{num - 1}")
        entries[lid] = las
    timing = _velodyne_model(num, float(res), path)
    # The VLS-128 driver multiplies by its own 4 mm constant whatever the YAML says.
    resolution = 0.004 if timing.model == "VLS-128" else float(res)
    elev, azoff, origin = [], [], []
    for lid in range(num):
        las = entries[lid]
        w = float(las["vert_correction"])
        v = float(las.get("vert_offset_correction", 0.0) or 0.0)
        h = float(las.get("horiz_offset_correction", 0.0) or 0.0)
        # Rounding drops the radian round trip's last-bit noise (-14.999999999999998).
        elev.append(round(math.degrees(w), 9))
        azoff.append(round(math.degrees(float(las["rot_correction"])), 9))
        origin.append([round(-v * math.sin(w), 12), round(h, 12), round(v * math.cos(w), 12)])
    columns = int(math.floor(1.0 / (rate_hz * timing.cycle_s) + 1e-9))
    has_origin = any(any(c != 0 for c in o) for o in origin)
    return {
        "name": timing.model,
        "kind": "spinning",
        "rate_hz": rate_hz,
        "columns": columns,
        "column_period_s": timing.cycle_s,
        "min_range_m": timing.min_range_m,
        "max_range_m": timing.max_range_m,
        "range_resolution_m": resolution,
        "start_azimuth_deg": 180.0,
        "spin": "cw",
        "beams": {"elevation_deg": elev, "azimuth_offset_deg": azoff,
                  "time_offset_s": timing.offsets(num),
                  "origin_m": origin if has_origin else None},
        "noise": {"detect_range_m": timing.max_range_m / 2},
        "source": str(path),
    }
