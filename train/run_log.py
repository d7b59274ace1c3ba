"""A training run's log: `log.csv` and, when asked for and installed, TensorBoard events."""

from __future__ import annotations

import sys
from pathlib import Path

from common.atomic import write_text


class RunLog:
    """The CSV log (rewritten atomically from the history each epoch) and TensorBoard."""

    def __init__(self, directory: Path, log_format: str, enabled: bool):
        self.path = directory / "log.csv"
        self.enabled = enabled
        self.tb = None
        if enabled and log_format == "tensorboard":
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                print("lidarcap train: tensorboard is not installed; logging to CSV only", file=sys.stderr)
            else:
                self.tb = SummaryWriter(str(directory / "tb"))

    def write(self, history: list[dict[str, float]]) -> None:
        if not self.enabled or not history:
            return
        cols = list(dict.fromkeys(k for row in history for k in row))
        lines = [",".join(cols)]
        for row in history:
            lines.append(",".join("" if row.get(c) is None else f"{row[c]:.8g}" for c in cols))
        write_text(self.path, "\n".join(lines) + "\n")
        if self.tb is not None:
            row = history[-1]
            for k, v in row.items():
                if k != "epoch" and v is not None:
                    self.tb.add_scalar(k, v, int(row["epoch"]))
            self.tb.flush()

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
