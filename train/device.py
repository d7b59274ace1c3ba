"""The device a run uses and how it is tuned: CUDA or CPU, glibc malloc, mixed precision."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import sys
import warnings

import torch

from common.errors import InputError
from train.distributed import DistInfo
from train.pointnet2 import fused_linear_supported


def resolve_device(name: str, dist: DistInfo = DistInfo()) -> torch.device:
    if name == "cuda" or (name == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise InputError("device: 'cuda' requested but no CUDA device is available; use 'auto' or 'cpu'")
        return torch.device("cuda", dist.local_rank % torch.cuda.device_count())
    return torch.device("cpu")


def tune_glibc_malloc() -> bool:
    """Keep freed memory in the heap (no trim, no mmap): large activations are then
    reused instead of page-faulted in on every step. Same effect as the environment
    variables MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=1e11, but set at run time."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_max = -1, -4
    return bool(libc.mallopt(m_mmap_max, 0)) and bool(libc.mallopt(m_trim_threshold, 1 << 40))


def autocast(device: torch.device, enabled: bool):
    """Mixed precision when `enabled`: float16 on CUDA, bfloat16 on a CPU whose oneDNN
    runs it. Elsewhere (AVX2-only CPUs) torch would emulate the bfloat16 products, about
    10x slower than float32 (one Linear on a Zen 1), so the run stays float32 and says so once."""
    if not enabled:
        return contextlib.nullcontext()
    if device.type == "cpu" and not fused_linear_supported(torch.bfloat16):
        _warn_cpu_amp_off()
        return contextlib.nullcontext()
    dtype = torch.float16 if device.type == "cuda" else torch.bfloat16
    return torch.autocast(device.type, dtype=dtype)


@functools.cache
def _warn_cpu_amp_off() -> None:
    warnings.warn("amp: oneDNN has no bfloat16 matrix product on this CPU; running in float32 "
                  "instead (emulated bfloat16 would be several times slower)", RuntimeWarning, stacklevel=3)
