"""Training, fine-tuning and prediction loops.

One process or many under `torchrun` (DDP: gloo on CPU, nccl on CUDA; rank 0 alone
writes files). Checkpoints are written atomically at the end of every `save_every`
epochs and hold everything a resumed run needs to continue exactly: model,
optimiser, scheduler, loss scaler, epoch, history and every rank's RNG state. The
data order and augmentation are functions of (seed, epoch), so they need no state.
Checkpoints hold only tensors and plain values and are read weights-only: they are
shared between people, and loading one must never run code from it.

Files in `checkpoint_dir`: `last.pt`, `best.pt` (best validation loss or MPJPE, or
training loss without validation data), `log.csv`, `config.yaml`, and TensorBoard
events under `tb/` when asked for and installed.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import functools
import io
import math
import os
import pickle
import random
import re
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
import yaml
from torch import nn

from common.atomic import atomic_path, write_text
from common.config import from_dict, to_dict
from common.errors import InputError
from train.config import RESUMABLE_CHANGES, TrainConfig
from train.windows import WindowDataset
from train.pointnet2 import fused_linear_supported

CHECKPOINT_FORMAT = "lidarcap-synth/train-checkpoint"
# Version 2: tensors and plain values only, read weights-only. Version 1 (numpy and Python
# RNG objects) is still read, see load_checkpoint.
CHECKPOINT_VERSION = 2


class TrainingDiverged(RuntimeError):
    """The loss (or a parameter) became NaN or inf; the last good checkpoint is kept."""


# ---------------------------------------------------------------------------
# Process set-up


@dataclasses.dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def dist_from_env() -> DistInfo:
    """Rank and world size as set by torchrun (one process when unset)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return DistInfo(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))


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


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _plain_rng(python: tuple, numpy_state: tuple) -> dict[str, Any]:
    """`random.getstate()` and `np.random.get_state()` as tensors and plain values, which a
    weights-only checkpoint can hold."""
    py_version, py_state, gauss_next = python
    _, key, pos, has_gauss, gauss = numpy_state
    return {"python": {"version": py_version, "state": torch.tensor(py_state, dtype=torch.int64),
                       "gauss_next": gauss_next},
            "numpy": {"key": torch.from_numpy(np.asarray(key).astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "gauss": float(gauss)}}


def _rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), **_plain_rng(random.getstate(), np.random.get_state())}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    py = state["python"]
    random.setstate((py["version"], tuple(py["state"].tolist()), py["gauss_next"]))
    npy = state["numpy"]
    np.random.set_state(("MT19937", npy["key"].numpy().astype(np.uint32), npy["pos"], npy["has_gauss"],
                         npy["gauss"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ---------------------------------------------------------------------------
# Model, loss and checkpoints


def build_model(cfg: TrainConfig) -> nn.Module:
    from motions.body import load_body_model
    from train.body_layer import SkeletonJoints
    from train.model import LiDARCap

    body = load_body_model(cfg.body)
    # Skeleton joints need no vertices: skip the skinning. Regressed joints (the official
    # get_full_joints) are J_regressor @ posed vertices and need the whole body.
    layer = SkeletonJoints(body) if cfg.model.body_joints == "skeleton" else body.torch_module()
    return LiDARCap(cfg.model, layer)


def compute_loss(cfg: TrainConfig, out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]):
    from train.losses import lidarcap_loss

    return lidarcap_loss(cfg.loss, out, batch)


def save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    buf = io.BytesIO()
    torch.save(payload, buf)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buf.getvalue())


class _LegacyDtype:
    """Stands in for `numpy.dtype` while reading a version-1 checkpoint: accepts only a
    plain number type (e.g. 'u4'), so no numpy constructor sees the file's arguments."""

    def __init__(self, spec: Any, align: Any = False, copy: Any = True):
        if not (isinstance(spec, str) and re.fullmatch(r"[biuf][1248]", spec)):
            raise pickle.UnpicklingError(f"numpy dtype {spec!r} is not a plain number type")
        self.dtype = np.dtype(spec)

    def __setstate__(self, state: Any) -> None:
        order = state[1] if isinstance(state, tuple) and len(state) > 1 else None
        if order in ("<", ">"):
            self.dtype = self.dtype.newbyteorder(order)
        elif order not in ("|", "="):
            raise pickle.UnpicklingError(f"numpy dtype state {state!r} is not understood")


class _LegacyArray:
    """Stands in for `numpy.ndarray` while reading a version-1 checkpoint: decodes the raw
    bytes of a number array (`.array`) and nothing else."""

    array: np.ndarray

    def __setstate__(self, state: Any) -> None:
        ok = (isinstance(state, tuple) and len(state) == 5 and isinstance(state[1], tuple)
              and all(isinstance(d, int) and d >= 0 for d in state[1])
              and isinstance(state[2], _LegacyDtype) and isinstance(state[4], bytes))
        if not ok or len(state[4]) != math.prod(state[1]) * state[2].dtype.itemsize:
            raise pickle.UnpicklingError("a numpy array in the file is not a plain number array")
        order = "F" if state[3] else "C"
        self.array = np.frombuffer(state[4], dtype=state[2].dtype).reshape(state[1], order=order).copy()


def _legacy_reconstruct(subtype: Any, shape: Any, typecode: Any) -> _LegacyArray:
    if subtype is not _LegacyArray:
        raise pickle.UnpicklingError("only plain numpy arrays can be read from a version-1 checkpoint")
    return _LegacyArray()


# Version 1 pickled the numpy RNG key as an ndarray. These names resolve to the inert
# stand-ins above (never to numpy itself) under the weights-only unpickler; numpy 1 and 2
# spell the reconstruct function differently.
_LEGACY_GLOBALS = [(_legacy_reconstruct, "numpy._core.multiarray._reconstruct"),
                   (_legacy_reconstruct, "numpy.core.multiarray._reconstruct"),
                   (_LegacyArray, "numpy.ndarray"), (_LegacyDtype, "numpy.dtype")]


def _rng_from_legacy(state: dict[str, Any]) -> dict[str, Any]:
    """A version-1 RNG state (Python and numpy tuples) in the version-2 layout."""
    name, key, *rest = state["numpy"]
    return {**state, **_plain_rng(state["python"], (name, key.array, *rest))}


# What every use of a checkpoint needs, and what `train --resume` needs on top.
MODEL_KEYS = ("config", "model")
RESUME_KEYS = ("optimizer", "scheduler", "scaler", "epoch", "history", "best", "rng", "frozen")
_KEY_TYPES: dict[str, type | tuple[type, ...]] = {
    "config": dict, "model": dict, "optimizer": dict, "scheduler": dict, "scaler": dict, "epoch": int,
    "history": list, "best": (dict, type(None)), "rng": list, "frozen": list}


def load_checkpoint(path: str | Path, keys: tuple[str, ...] = MODEL_KEYS) -> dict[str, Any]:
    """Read a checkpoint written by `save_checkpoint` without running any code from it
    (weights-only unpickling), with `keys` present; InputError for anything else.

    Version-1 checkpoints (numpy RNG key) are read through inert stand-ins for the three
    numpy names they use and come back in the version-2 layout."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    try:
        with torch.serialization.safe_globals(_LEGACY_GLOBALS):
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # the weights-only unpickler met something else
        raise InputError(f"{path}: refused: {_refusal_reason(str(exc))}; a checkpoint may hold only tensors "
                         f"and plain values (nothing in it was run)") from None
    except Exception as exc:  # torch raises many types for a corrupt or foreign file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {first})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path}: not a lidarcap-synth training checkpoint")
    version = ckpt.get("version")
    if version not in (1, CHECKPOINT_VERSION):
        raise InputError(f"{path}: checkpoint version {version}, expected 1 or {CHECKPOINT_VERSION}")
    for key in keys:
        if key not in ckpt:
            raise InputError(f"{path}: checkpoint key '{key}' is missing")
        if not isinstance(ckpt[key], _KEY_TYPES[key]):
            raise InputError(f"{path}: checkpoint key '{key}': expected {_type_names(_KEY_TYPES[key])}, "
                             f"got {type(ckpt[key]).__name__}")
    if "model" in keys and not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                   for k, v in ckpt["model"].items()):
        raise InputError(f"{path}: checkpoint key 'model': expected a state dict of named tensors")
    if version == 1 and isinstance(ckpt.get("rng"), list):
        try:
            ckpt["rng"] = [_rng_from_legacy(s) for s in ckpt["rng"]]
        except (TypeError, ValueError, KeyError, AttributeError, RuntimeError) as exc:
            raise InputError(f"{path}: checkpoint key 'rng': not a version-1 RNG state ({exc})") from None
    return ckpt


def _refusal_reason(message: str) -> str:
    """The one-line cause inside torch's multi-line weights-only error (which goes on to
    suggest weights_only=False: advice not to pass on for a file from elsewhere)."""
    found = re.search(r"GLOBAL (\S+)", message)
    if found:
        return f"loading it would call {found.group(1)}"
    inner = re.search(r"WeightsUnpickler error:(.*?)(Check the documentation|$)", message, re.S)
    text = inner.group(1) if inner else message
    return " ".join(text.split()) or "not a weights-only file"


def _type_names(types: type | tuple[type, ...]) -> str:
    types = types if isinstance(types, tuple) else (types,)
    return " or ".join("None" if t is type(None) else t.__name__ for t in types)


def config_from_checkpoint(ckpt: dict[str, Any], source: str = "checkpoint") -> TrainConfig:
    return from_dict(TrainConfig, ckpt["config"], source=source)


def model_from_checkpoint(path: str | Path, body: str | None = None) -> tuple[nn.Module, TrainConfig]:
    """The model of a checkpoint with its weights, in eval mode on CPU."""
    ckpt = load_checkpoint(path)
    cfg = config_from_checkpoint(ckpt, str(path))
    if body is not None:
        cfg = dataclasses.replace(cfg, body=body)
    model = build_model(cfg)
    _load_weights(model, ckpt["model"], path)
    return model.eval(), cfg


def _load_weights(model: nn.Module, state: dict[str, torch.Tensor], path: str | Path) -> None:
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{path}: the weights do not fit this model configuration or body model ({exc})") \
            from None


@contextlib.contextmanager
def _restoring(path: Path, what: str) -> Iterator[None]:
    """InputError naming the checkpoint when a saved state cannot be put back."""
    try:
        yield
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise InputError(f"{path}: the saved {what} cannot be restored ({type(exc).__name__}: {exc})") from None


def _config_changes(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> list[str]:
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        name = f"{prefix}{k}"
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _config_changes(a, b, name + ".")
        elif a != b:
            out.append(name)
    return out


def unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def freeze_encoder(model: nn.Module) -> list[str]:
    """Stop gradients into the point encoder; returns the frozen parameter names."""
    encoder = getattr(unwrap(model), "encoder", None)
    if not isinstance(encoder, nn.Module):
        raise InputError("finetune --freeze-encoder: this model has no 'encoder' submodule")
    names = []
    for name, p in encoder.named_parameters():
        p.requires_grad_(False)
        names.append(f"encoder.{name}")
    return names


# ---------------------------------------------------------------------------
# Metrics used during training (the full protocol lives in train.metrics / evaluate)


def root_aligned_mpjpe_sum(pred: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> tuple[float, int]:
    """Sum over valid frames of the mean root-aligned joint error (m) and the frame count."""
    p = pred - pred[..., :1, :]
    g = gt - gt[..., :1, :]
    err = (p - g).norm(dim=-1).mean(-1)[valid]
    return float(err.sum()), int(err.numel())


# ---------------------------------------------------------------------------
# Logging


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


# ---------------------------------------------------------------------------
# The loop


@dataclasses.dataclass
class TrainResult:
    epochs_done: int
    history: list[dict[str, float]]
    best: dict[str, float] | None
    checkpoint_dir: Path
    model: nn.Module   # the trained model (unwrapped from DDP)


ModelFactory = Callable[[TrainConfig], nn.Module]
LossFn = Callable[[TrainConfig, dict, dict], tuple[torch.Tensor, dict[str, torch.Tensor]]]


def _loader(ds: WindowDataset, batch: int, dist: DistInfo, shuffle: bool, seed: int, workers: int,
            device: torch.device) -> tuple[torch.utils.data.DataLoader, torch.utils.data.Sampler]:
    # A DistributedSampler even for one process: rank r takes every world-th index
    # of one (seed, epoch) permutation, so the ranks' batches together are exactly
    # the single-process global batch.
    sampler = torch.utils.data.DistributedSampler(ds, num_replicas=dist.world, rank=dist.rank,
                                                  shuffle=shuffle, seed=seed, drop_last=False)
    loader = torch.utils.data.DataLoader(ds, batch_size=batch, sampler=sampler, num_workers=workers,
                                         pin_memory=device.type == "cuda")
    return loader, sampler


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _all_sum(values: list[float], dist: DistInfo, device: torch.device) -> list[float]:
    if not dist.active:
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    torch.distributed.all_reduce(t)
    return t.tolist()


@torch.no_grad()
def evaluate_loss(model: nn.Module, loader, cfg: TrainConfig, device: torch.device,
                  loss_fn: LossFn) -> dict[str, float]:
    """Mean loss (and parts) per window and root-aligned MPJPE (mm) over a loader."""
    model.eval()
    sums: dict[str, float] = {}
    n_windows = 0
    err_sum, n_frames = 0.0, 0
    for batch in loader:
        batch = _to(batch, device)
        with autocast(device, cfg.amp):
            out = model(batch["points"])
        out = {k: v.float() for k, v in out.items()}
        total, parts = loss_fn(cfg, out, batch)
        b = batch["points"].shape[0]
        for k, v in {"loss": total, **parts}.items():
            sums[k] = sums.get(k, 0.0) + float(v) * b
        n_windows += b
        e, n = root_aligned_mpjpe_sum(out["joints"], batch["joints"], batch["valid"])
        err_sum += e
        n_frames += n
    res = {k: v / max(1, n_windows) for k, v in sums.items()}
    res["mpjpe_mm"] = 1000.0 * err_sum / max(1, n_frames)
    return res


def train(cfg: TrainConfig, *, resume: bool = False, init_from: str | Path | None = None,
          freeze: bool = False, model_factory: ModelFactory = build_model,
          loss_fn: LossFn = compute_loss, dist: DistInfo | None = None) -> TrainResult:
    """Train (or fine-tune from `init_from`) according to `cfg`.

    Under torchrun, initialise the process group first (`with distributed(...)`);
    `dist` defaults to the environment's ranks then, else to one process.
    """
    if dist is None:
        dist = dist_from_env() if torch.distributed.is_initialized() else DistInfo()
    device = resolve_device(cfg.device, dist)
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    elif dist.active and device.type == "cpu":
        # Processes sharing one machine's cores: split them instead of oversubscribing.
        local = int(os.environ.get("LOCAL_WORLD_SIZE", dist.world))
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // local))
    if cfg.tune_malloc:
        tune_glibc_malloc()
    out_dir = Path(cfg.checkpoint_dir)
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"

    source = None
    if init_from is not None:
        source = load_checkpoint(init_from)
        src_cfg = config_from_checkpoint(source, str(init_from))
        if to_dict(src_cfg.model) != to_dict(cfg.model) or src_cfg.body != cfg.body:
            if dist.main:
                print(f"lidarcap finetune: using the model and body settings of {init_from}", file=sys.stderr)
            cfg = dataclasses.replace(cfg, model=src_cfg.model, body=src_cfg.body)

    start = None
    if resume and last_path.is_file():
        start = load_checkpoint(last_path, MODEL_KEYS + RESUME_KEYS)
        changed = [k for k in _config_changes(start["config"], to_dict(cfg)) if k not in RESUMABLE_CHANGES]
        if changed:
            raise InputError(f"{last_path}: cannot resume with a changed configuration ({', '.join(changed)}); "
                             f"only {', '.join(RESUMABLE_CHANGES)} may change")
    elif last_path.is_file() and not resume:
        raise InputError(f"{out_dir}: already holds a checkpoint (last.pt); pass --resume to continue it "
                         f"or choose another checkpoint_dir")
    elif resume and dist.main:
        print(f"lidarcap: no checkpoint in {out_dir} yet; starting from epoch 0", file=sys.stderr)
    if start is not None and bool(start["frozen"]) != freeze:
        raise InputError(f"{last_path}: the run was started {'with' if start['frozen'] else 'without'} "
                         f"--freeze-encoder; resume it the same way")

    seed_everything(cfg.seed)
    model = model_factory(cfg)
    if source is not None:
        _load_weights(model, source["model"], init_from)
    frozen = freeze_encoder(model) if freeze else []
    model.to(device)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
        optimizer, mode="min", factor=cfg.optim.plateau_factor, patience=cfg.optim.plateau_patience,
        threshold=cfg.optim.plateau_threshold, threshold_mode="rel", min_lr=cfg.optim.min_lr)
    scaler = torch.amp.GradScaler("cuda", enabled=cfg.amp and device.type == "cuda")

    epoch0, history, best = 0, [], None
    if start is not None:
        _load_weights(model, start["model"], last_path)
        with _restoring(last_path, "optimizer, scheduler or loss-scaler state"):
            optimizer.load_state_dict(start["optimizer"])
            scheduler.load_state_dict(start["scheduler"])
            scaler.load_state_dict(start["scaler"])
        epoch0, history, best = start["epoch"], start["history"], start["best"]
    # Each rank draws its own dropout masks; a resumed run restores them exactly.
    rng_states = start["rng"] if start is not None else None
    if rng_states is not None and len(rng_states) == dist.world:
        with _restoring(last_path, "RNG state"):
            _set_rng_state(rng_states[dist.rank])
    else:
        if rng_states is not None and dist.main:
            print("lidarcap: resuming with a different number of processes; dropout draws will differ",
                  file=sys.stderr)
        seed_everything(cfg.seed + 1000003 * dist.rank)

    if dist.active:
        model = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)

    train_ds = WindowDataset(cfg.data.train, cfg.data, seed=cfg.seed, train=True)
    train_loader, train_sampler = _loader(train_ds, cfg.batch_size, dist, True, cfg.seed,
                                          cfg.data.num_workers, device)
    val_loader = None
    if cfg.data.val and dist.main:
        val_ds = WindowDataset(cfg.data.val, cfg.data, seed=cfg.seed, train=False)
        val_loader, _ = _loader(val_ds, cfg.eval_batch_size, DistInfo(), False, cfg.seed,
                                cfg.data.num_workers, device)

    log = RunLog(out_dir, cfg.log_format, dist.main)
    if dist.main:
        write_text(out_dir / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    from tqdm import tqdm

    try:
        for epoch in range(epoch0, cfg.epochs):
            t0 = time.perf_counter()
            train_ds.set_epoch(epoch)
            train_sampler.set_epoch(epoch)
            model.train()
            if frozen:
                unwrap(model).encoder.eval()  # frozen BatchNorm statistics too
            sums: dict[str, float] = {}
            n_windows = 0
            bar = tqdm(train_loader, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch",
                       disable=not (dist.main and cfg.progress), leave=False, dynamic_ncols=True)
            for step, batch in enumerate(bar):
                batch = _to(batch, device)
                with autocast(device, cfg.amp):
                    out = model(batch["points"])
                out = {k: v.float() for k, v in out.items()}
                total, parts = loss_fn(cfg, out, batch)
                b = batch["points"].shape[0]
                values = [float(total.detach()) * b] + [float(v.detach()) * b for v in parts.values()] + [b]
                reduced = _all_sum(values, dist, device)
                if not all(math.isfinite(v) for v in reduced):
                    raise TrainingDiverged(_diverged_message(epoch, step, total, parts, last_path, cfg.amp))
                optimizer.zero_grad(set_to_none=True)
                scaler.scale(total).backward()
                if cfg.optim.grad_clip > 0:
                    scaler.unscale_(optimizer)
                    nn.utils.clip_grad_norm_(params, cfg.optim.grad_clip)
                scaler.step(optimizer)
                scaler.update()
                for k, v in zip(["loss", *parts], reduced[:-1]):
                    sums[k] = sums.get(k, 0.0) + v
                n_windows += int(reduced[-1])
                bar.set_postfix(loss=f"{reduced[0] / reduced[-1]:.4g}")
            bar.close()
            row: dict[str, float] = {"epoch": epoch + 1, "lr": optimizer.param_groups[0]["lr"]}
            row.update({f"train_{k}": v / n_windows for k, v in sums.items()})
            row["train_windows"] = n_windows
            if dist.active:
                _average_buffers(unwrap(model), dist)
            # Stepped on the training loss, as the official code does.
            scheduler.step(row["train_loss"])
            if not all(torch.isfinite(p).all() for p in model.parameters()):
                raise TrainingDiverged(_diverged_message(epoch, None, None, {}, last_path, cfg.amp))
            if val_loader is not None:
                val = evaluate_loss(unwrap(model), val_loader, cfg, device, loss_fn)
                row.update({f"val_{k}": v for k, v in val.items()})
            row["seconds"] = time.perf_counter() - t0
            history.append(row)
            key = {"val_loss": "val_loss", "val_mpjpe": "val_mpjpe_mm"}[cfg.best_on] \
                if cfg.data.val else "train_loss"
            improved = dist.main and (best is None or row[key] < best["value"])
            if improved:
                best = {"metric": key, "value": row[key], "epoch": epoch + 1}
            rng = _gather_rng(dist)
            if dist.main:
                log.write(history)
                if (epoch + 1) % cfg.save_every == 0 or epoch + 1 == cfg.epochs or improved:
                    payload = {
                        "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
                        "config": to_dict(cfg), "model": unwrap(model).state_dict(),
                        "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(),
                        "scaler": scaler.state_dict(), "epoch": epoch + 1, "history": history,
                        "best": best, "rng": rng, "frozen": frozen,
                        "init_from": None if init_from is None else str(init_from),
                    }
                    if (epoch + 1) % cfg.save_every == 0 or epoch + 1 == cfg.epochs:
                        save_checkpoint(last_path, payload)
                    if improved:
                        save_checkpoint(best_path, payload)
    finally:
        log.close()
    return TrainResult(epochs_done=len(history), history=history, best=best, checkpoint_dir=out_dir,
                       model=unwrap(model))


def _average_buffers(model: nn.Module, dist: DistInfo) -> None:
    """Average float buffers (BatchNorm running statistics) over the ranks.

    DDP only copies rank 0's buffers at the start of each forward pass, so after an
    epoch every replica holds statistics of its own shard; the average covers all
    the data and leaves the replicas identical.
    """
    for name, buf in model.named_buffers():
        if buf.is_floating_point() and not name.startswith("body."):  # the body layer is fixed
            torch.distributed.all_reduce(buf)
            buf.div_(dist.world)


def _gather_rng(dist: DistInfo) -> list[dict[str, Any]]:
    state = _rng_state()
    if not dist.active:
        return [state]
    states: list[Any] = [None] * dist.world
    torch.distributed.all_gather_object(states, state)
    return states


def _diverged_message(epoch: int, step: int | None, total, parts: dict, last: Path, amp: bool) -> str:
    where = f"epoch {epoch + 1}" + ("" if step is None else f", step {step + 1}")
    what = "a parameter became NaN or inf" if total is None else (
        f"the loss is {float(total.detach())} ({', '.join(f'{k}={float(v.detach()):.4g}' for k, v in parts.items())})")
    kept = f"the last good checkpoint {last} is kept" if last.is_file() else "no checkpoint was written yet"
    hint = "a lower optim.lr, optim.grad_clip > 0" + (" or amp: false" if amp else "")
    return f"training stopped at {where}: {what}; {kept}. Try {hint}"


# ---------------------------------------------------------------------------
# Prediction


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


def turn_outputs(out: dict[str, torch.Tensor], yaw: torch.Tensor) -> dict[str, torch.Tensor]:
    """Outputs turned by `yaw` (B,) about the vertical through each frame's pelvis."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    zero, one = torch.zeros_like(yaw), torch.ones_like(yaw)
    R = torch.stack([c, -s, zero, s, c, zero, zero, zero, one], dim=-1).reshape(-1, 1, 3, 3)
    turned = dict(out)
    rot = out["rotmats"].clone()
    rot[:, :, 0] = R @ rot[:, :, 0]
    turned["rotmats"] = rot
    for key in ("joints", "joints_stage1"):
        if key in out:
            pelvis = out[key][:, :, :1]
            turned[key] = (out[key] - pelvis) @ R.transpose(-1, -2) + pelvis
    return turned


# ---------------------------------------------------------------------------
# torchrun entry


@contextlib.contextmanager
def distributed(device_name: str) -> Iterator[DistInfo]:
    """Initialise the process group from torchrun's environment (no-op for one process)."""
    info = dist_from_env()
    if not info.active:
        yield info
        return
    use_cuda = device_name == "cuda" or (device_name == "auto" and torch.cuda.is_available())
    torch.distributed.init_process_group("nccl" if use_cuda else "gloo", rank=info.rank,
                                         world_size=info.world)
    try:
        yield info
    finally:
        torch.distributed.destroy_process_group()
