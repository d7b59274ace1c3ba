"""Smooth functions of time for procedural motion (numpy, vectorised over t).

Everything here is at least C1 in t, so motions built from them have bounded
accelerations; the procedural library relies on that to be smooth at any fps.
"""

from __future__ import annotations

import numpy as np


def smoothstep(x: np.ndarray) -> np.ndarray:
    """Quintic 0→1 on [0, 1], flat (zero first and second derivative) at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def ramp(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """0 before t0, 1 after t1, smoothstep between."""
    return smoothstep((np.asarray(t, float) - t0) / max(t1 - t0, 1e-9))


def window(t: np.ndarray, t0: float, t1: float, rise: float, fall: float | None = None) -> np.ndarray:
    """1 on [t0, t1], easing in over `rise` seconds before t0 and out over `fall` after t1."""
    fall = rise if fall is None else fall
    return ramp(t, t0 - rise, t0) * (1.0 - ramp(t, t1, t1 + fall))


def bump(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """A periodic bump on the unit cycle: 1 at `centre` (cycle fraction), about `width` wide.

    exp(κ(cos Δ − 1)) is C∞ and periodic; κ sets the full width at half height.
    """
    kappa = np.log(2.0) / (1.0 - np.cos(np.pi * width))
    return np.exp(kappa * (np.cos(2 * np.pi * (np.asarray(phase) - centre)) - 1.0))


def periodic_window(phase: np.ndarray, start: float, stop: float, soft: float) -> np.ndarray:
    """1 while the cycle fraction is in [start, stop) (wrapping), with smooth edges `soft` wide."""
    p = np.mod(np.asarray(phase) - start, 1.0)
    length = np.mod(stop - start, 1.0) or 1.0
    rise = ramp(p, -soft / 2, soft / 2) + ramp(p, 1 - soft / 2, 1 + soft / 2)
    fall = ramp(p, length - soft / 2, length + soft / 2)
    return np.clip(rise - fall, 0.0, 1.0) if length < 1.0 else np.ones_like(p)


def keyframes(t: np.ndarray, times, values) -> np.ndarray:
    """Ease from key to key (smoothstep), holding before the first and after the last.

    `values` (K,) or (K, D); the motion comes to rest at every key, as a held gesture does.
    """
    times = np.asarray(times, float)
    values = np.asarray(values, float)
    t = np.asarray(t, float)
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = smoothstep((t - times[k]) / np.maximum(times[k + 1] - times[k], 1e-9))
    if values.ndim > 1:
        s = s[:, None]
    return values[k] * (1 - s) + values[k + 1] * s


def smooth_noise(t: np.ndarray, rng: np.random.Generator, dims: int, freq: float = 0.3,
                 amp: float = 1.0, terms: int = 3) -> np.ndarray:
    """Band-limited noise (T, dims): a few sinusoids near `freq` Hz with random phases.

    The number of draws does not depend on len(t), so a seed gives the same noise at any fps.
    """
    f = freq * rng.uniform(0.6, 1.6, (terms, dims))
    ph = rng.uniform(0, 2 * np.pi, (terms, dims))
    a = rng.uniform(0.5, 1.0, (terms, dims))
    a *= amp / np.sqrt(np.sum(a * a, axis=0) / 2)  # RMS ≈ amp
    t = np.asarray(t, float)[:, None, None]
    return np.sum(a * np.sin(2 * np.pi * f * t + ph), axis=1)
