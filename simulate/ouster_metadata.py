"""Ouster metadata JSON (legacy flat fw 2.x, nested fw 2.1+/3.x) -> our sensor dict.

Ouster's conventions (reference/sensors.md 2.2) in the terms of simulate.sensors:
theta_enc = 2 pi - 2 pi c / W and theta_az = -beam_azimuth_angles, so
start_azimuth_deg = 360 and azimuth_offset_deg = -beam_azimuth_angles; the beam
origin sits lidar_origin_to_beam_origin_mm out along the encoder direction, and the
range is measured from the lidar axis (range_offset_m).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from common.errors import InputError
from simulate.vendor_numbers import is_number, number_list

# The (columns, rate_hz) modes Ouster firmware offers: 512/1024/2048 x 10/20 Hz within
# columns * Hz <= 20480 (reference/sensors.md 2.3), and 4096 x 5 Hz on select units
# (ouster-sdk's lidar_mode enum). Any other pair is not a sensor that exists.
OUSTER_MODES = ((512, 10.0), (512, 20.0), (1024, 10.0), (1024, 20.0), (2048, 10.0), (4096, 5.0))


def read_ouster_metadata(path: Path) -> dict:
    """Our sensor dict from an Ouster metadata JSON file."""
    return ouster_sensor_dict(_read_json(path), path)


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

    alt = number_list(get("beam_altitude_angles", "beam_intrinsics"), f"{path}: beam_altitude_angles")
    n = len(alt)
    if n == 0:
        raise InputError(f"{path}: beam_altitude_angles is empty")
    az = number_list(get("beam_azimuth_angles", "beam_intrinsics"), f"{path}: beam_azimuth_angles", n)
    n_x_mm = get("lidar_origin_to_beam_origin_mm", "beam_intrinsics")
    if not is_number(n_x_mm):
        raise InputError(f"{path}: lidar_origin_to_beam_origin_mm: expected a finite number, got {n_x_mm!r}")
    n_z_mm = 0.0
    b2l = get("beam_to_lidar_transform", "beam_intrinsics", required=False)
    if b2l is not None:
        b2l = number_list(b2l, f"{path}: beam_to_lidar_transform", 16)
        n_x_mm, n_z_mm = b2l[3], b2l[11]
    l2s = number_list(get("lidar_to_sensor_transform", "lidar_intrinsics"),
                       f"{path}: lidar_to_sensor_transform", 16)
    l2s = [v * (0.001 if i in (3, 7, 11) else 1.0) for i, v in enumerate(l2s)]
    mode = get("lidar_mode", "config_params")
    try:
        cols_s, rate_s = str(mode).lower().split("x")
        columns, rate = int(cols_s), float(rate_s)
    except ValueError:
        raise InputError(f"{path}: lidar_mode: expected '<columns>x<rate>' like '1024x10', got {mode!r}") from None
    check_ouster_mode(columns, rate, f"{path}: lidar_mode {mode!r}")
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
        window = number_list(window, f"{path}: column_window", 2)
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


def is_ouster(name: str) -> bool:
    """Our presets are named ouster-*, metadata files give prod_line OS-1-64, OS-0-128, ..."""
    n = name.lower().replace("-", "").replace("_", "")
    return n.startswith(("ouster", "os0", "os1", "os2", "osdome"))


def check_ouster_mode(columns: int, rate_hz: float, where: str) -> None:
    if (columns, rate_hz) not in OUSTER_MODES:
        modes = ", ".join(f"{c}x{r:g}" for c, r in OUSTER_MODES)
        raise InputError(f"{where}: not an Ouster lidar mode; expected one of {modes}")


def _ouster_family(prod_line: str) -> str:
    p = prod_line.upper().replace("-", "")
    return next((f for f in ("OS0", "OS1", "OS2") if p.startswith(f)), "OS1")


# OS1 minimum range from reference/sensors.md 5; maxima from the datasheets
# (not in the reference docs; [unverified]).
_OUSTER_RANGE = {"OS0": (0.3, 50.0), "OS1": (0.3, 120.0), "OS2": (0.3, 240.0)}


def _read_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
