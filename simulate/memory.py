"""The memory bound of a simulation: a sequence is simulated and written whole, so its
frames must fit in memory; checked before anything runs."""

from __future__ import annotations

import os

import numpy as np

from common.config import ConfigError
from common import layout
from simulate.config import SPLITS, SimulateConfig, SplitConfig

# Peak memory while one sequence is simulated and assembled, in copies of its per-frame
# arrays: the sequence as simulated, the chunk read back and its padded copy are held at
# once. Measured: 44 KB per frame (peak RSS, 400 → 1600 frames of one waving sequence at
# 12 m), about 3 x the 13.6 KB its fixed-size arrays had then (the per-point labels have
# since added 8 KB a frame, counted here).
MEMORY_COPIES = 3


def frame_bytes(cfg: SimulateConfig) -> int:
    """Bytes of the fixed-size arrays of one frame of a sequence (layout.OFFICIAL_KEYS, the
    extras the simulator writes, and IMU readings when asked for); the variable-length crop
    points come on top."""
    extras = ["seq_id", "frame_id", "distance", "sensor_height", "is_pad", "body_label", "boundary_label",
              "sensor_id"]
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
        # The split writer's buffer, and its joined copy when it is written.
        need = sc.frames * per * workers + 2 * layout.FLUSH_BYTES
        if sc.sequences and need > available:
            at_once = f" x {workers} workers" if workers > 1 else ""
            raise ConfigError(
                f"{split}.frames: {sc.frames} frames in one sequence need about {need / 2**30:.1f} GiB of memory "
                f"({per / 1024:.0f} KiB a frame{at_once}) while it is simulated, more than the "
                f"{available / 2**30:.1f} GiB available; use more, shorter sequences ({split}.sequences) "
                f"of at most {max(0, available - 2 * layout.FLUSH_BYTES) // (per * workers)} frames")
