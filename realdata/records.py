"""What every real-data reader yields: crop sequences, plus a summary of what it skipped."""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any, Iterable, Iterator

import numpy as np

# How many example item ids the summary keeps per skip reason.
_EXAMPLES_PER_REASON = 5


@dataclasses.dataclass
class CropSequence:
    """Consecutive frames of one person from one source, in one output frame.

    `points[t]` holds the variable-count crop of frame t (float64, metres). The
    optional label arrays have a leading axis of length T = len(points); `None`
    means the source has no such label.
    """

    source: str
    source_id: str
    frame_ids: list[str]
    points: list[np.ndarray]
    timestamps: np.ndarray                     # (T,) seconds
    distance: np.ndarray                       # (T,) horizontal range sensor → person, m
    center: np.ndarray | None = None           # (T, 3) box centre in the sensor frame
    sensor_height: float | None = None         # sensor above ground, m
    pose: np.ndarray | None = None             # (T, 72) SMPL axis-angle
    shape: np.ndarray | None = None            # (T, 10) betas
    trans: np.ndarray | None = None            # (T, 3) SMPL transl
    full_joints: np.ndarray | None = None      # (T, 24, 3)
    keypoints: np.ndarray | None = None        # (T, 24, 3) measured joints at SMPL slots
    keypoints_mask: np.ndarray | None = None   # (T, 24) bool: slot holds a measurement
    fixed_points: np.ndarray | None = None     # (T, 512, 3) when the source stores fixed clouds

    def __len__(self) -> int:
        return len(self.points)

    @property
    def has_labels(self) -> bool:
        return self.pose is not None


class Summary:
    """Counts of kept and skipped items (and of kept items with a caveat), with reasons
    and a few example ids."""

    def __init__(self) -> None:
        self.skipped: Counter[str] = Counter()
        self.warnings: Counter[str] = Counter()
        self.examples: dict[str, list[str]] = {}
        self.kept_frames = 0
        self.kept_sequences = 0
        self.notes: list[str] = []

    def _count(self, counter: Counter[str], reason: str, item: str, count: int) -> None:
        counter[reason] += count
        examples = self.examples.setdefault(reason, [])
        if len(examples) < _EXAMPLES_PER_REASON:
            examples.append(item)

    def skip(self, reason: str, item: str, count: int = 1) -> None:
        self._count(self.skipped, reason, item, count)

    def warn(self, reason: str, item: str, count: int = 1) -> None:
        self._count(self.warnings, reason, item, count)

    def keep(self, seq: CropSequence) -> None:
        self.kept_sequences += 1
        self.kept_frames += len(seq)

    def note(self, text: str) -> None:
        if text not in self.notes:
            self.notes.append(text)

    def to_dict(self) -> dict[str, Any]:
        return {
            "kept_frames": self.kept_frames,
            "kept_sequences": self.kept_sequences,
            "skipped": dict(sorted(self.skipped.items())),
            "warnings": dict(sorted(self.warnings.items())),
            "examples": {k: list(v) for k, v in sorted(self.examples.items())},
            "notes": list(self.notes),
        }

    def merge(self, d: dict[str, Any]) -> None:
        """Add the counts of another summary's `to_dict()`."""
        self.kept_frames += d["kept_frames"]
        self.kept_sequences += d["kept_sequences"]
        self.skipped.update(d["skipped"])
        self.warnings.update(d["warnings"])
        for reason, items in d["examples"].items():
            ex = self.examples.setdefault(reason, [])
            ex.extend(items[: max(0, _EXAMPLES_PER_REASON - len(ex))])
        for n in d["notes"]:
            self.note(n)

    def format(self) -> str:
        lines = [f"kept {self.kept_frames} frames in {self.kept_sequences} sequences"]
        for reason, n in sorted(self.skipped.items()):
            lines.append(f"  skipped {n}: {reason} (e.g. {', '.join(self.examples[reason])})")
        for reason, n in sorted(self.warnings.items()):
            lines.append(f"  warning {n}: {reason} (e.g. {', '.join(self.examples[reason])})")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def contiguous_runs(steps: Iterable[int], max_gap: int = 1) -> Iterator[slice]:
    """Slices of a sorted index list where consecutive steps differ by at most `max_gap`.

    Sequences for the temporal model must be evenly sampled, so a track with a
    missing or filtered frame is cut into separate runs.
    """
    steps = list(steps)
    start = 0
    for i in range(1, len(steps) + 1):
        if i == len(steps) or steps[i] - steps[i - 1] > max_gap:
            if i > start:
                yield slice(start, i)
            start = i


class Reader:
    """Base of the readers. Work comes in named units (a group of frames, a sequence,
    a segment) so that a conversion can resume unit by unit."""

    name: str
    summary: Summary
    points_frame = "sensor"   # "box" when crops are centred on their boxes

    def units(self) -> list[str]:
        raise NotImplementedError

    def unit_sequences(self, unit: str) -> Iterator[CropSequence]:
        raise NotImplementedError

    def sequences(self) -> Iterator[CropSequence]:
        for unit in self.units():
            yield from self.unit_sequences(unit)
