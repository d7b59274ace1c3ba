"""A model's outputs for the windows of a dataset, in the data's axes."""

from __future__ import annotations

from typing import Iterator

import torch
from torch import nn

from train.device import autocast
from train.view import turn_outputs
from train.windows import WindowDataset


@torch.no_grad()
def predict(model: nn.Module, ds: WindowDataset, batch_size: int, device: torch.device,
            amp: bool = False, progress: bool = True) -> Iterator[tuple[dict, dict]]:
    """Yield (model outputs, batch) on CPU for the windows of `ds` in order, the
    outputs turned back into the data's axes when the input was turned (`view`)."""
    from tqdm import tqdm

    model.eval().to(device)
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=False)
    for batch in tqdm(loader, desc="evaluate", unit="batch", disable=not progress, leave=False):
        with autocast(device, amp):
            out = model(batch["points"].to(device))
        out = {k: v.float().cpu() for k, v in out.items()}
        yield turn_outputs(out, batch["view_yaw"]), batch
