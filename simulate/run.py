"""One run of the synthetic dataset generator: motion clips → posed bodies → scans → LiDARCap files.

Work is split into sequences, each drawn from its own seed stream (simulate.sequence), so
a sequence's bytes never depend on which other sequences ran, in which order or on which
machine. Each finished sequence is cached as a chunk file; the dataset files are
assembled from the chunks in sequence order. Hence `--resume` (skip cached chunks),
`--shard i/N` (sequences with index % N == i) and `merge` (assemble the chunks of all
shards) give the same bytes as one uninterrupted run. The sequences run in this process,
in worker processes (`workers`) or as Ray tasks (`executor`, simulate.executors) writing
their chunks into a shared `out`; this process assembles them either way.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from common.atomic import locked, staged, sweep_temporaries
from common.config import from_dict, to_dict
from common.errors import InputError
from common.version import package_version
from simulate.assembly import assemble
from simulate.chunks import chunk_path, save_chunk
from simulate.config import SequencePlan, SimulateConfig, input_digest, plan_sequences
from simulate.memory import check_memory
from simulate.outdir import check_out, finish, finished, record_run, record_shard
from simulate.sequence import Context, simulate_sequence

if TYPE_CHECKING:
    from simulate.executors import RayExecutor


def parse_shard(text: str | None) -> tuple[int, int]:
    """'i/N' with 0 <= i < N; None = the whole job (0/1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise InputError(f"--shard: expected i/N (e.g. 0/4), got {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise InputError(f"--shard: expected 0 <= i < N, got {text!r}")
    return i, n


_WORKER: Context | None = None
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
# The Context of each config a Ray worker process has simulated, by input digest.
_RAY_CONTEXTS: dict[str, Context] = {}


def _one_thread() -> None:
    """Limit this process's BLAS and OpenMP pools to one thread (the pool workers' initializer).

    A forked worker keeps the pools numpy and scipy built at import (one thread per core),
    whatever the environment says by then, and the spinning threads of two workers fight
    over the cores: measured on 2 cores, two workers spent 2.19 ms of CPU per frame
    instead of 1.57 and made 871 instead of 1213 frames/s (docs/scaling.md).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _init_worker(cfg_dict: dict) -> None:
    global _WORKER
    _one_thread()
    _WORKER = Context(from_dict(SimulateConfig, cfg_dict))


def _work(out: str, plan: SequencePlan) -> int:
    save_chunk(chunk_path(Path(out), plan.index), simulate_sequence(_WORKER, plan))
    return plan.frames


def sequence_task(cfg_dict: dict, digest: str, version: str, cwd: str, out: str,
                  plan: SequencePlan) -> tuple[int, str]:
    """A Ray task: one sequence into its chunk file under `out`; returns (frames, host).

    The node must run the driver's code version and see the same input files (clips,
    sensor files, body) at the same paths: both are checked before anything is written,
    since either would silently change the bytes. Relative paths of the config are the
    driver's: the task works in the driver's working directory (a worker runs one task
    at a time).
    """
    try:
        os.chdir(cwd)
    except OSError:
        raise InputError(f"node {socket.gethostname()}: the driver's working directory {cwd} is not there; "
                         "run the driver from a shared path (or give absolute paths in the config)") from None
    if package_version() != version:
        raise InputError(f"node {socket.gethostname()} runs lidarcap-synth {package_version()}, the driver "
                         f"{version}: install the same code version on every node")
    _one_thread()   # also where the worker process had loaded numpy before this env applied
    ctx = _RAY_CONTEXTS.get(digest)
    if ctx is None:
        cfg = from_dict(SimulateConfig, cfg_dict)
        if input_digest(cfg) != digest:
            raise InputError(f"node {socket.gethostname()}: the config's input files (clips, sensor files, "
                             "body) differ from the driver's; every node needs the same files at the same paths")
        if len(_RAY_CONTEXTS) >= 4:     # a long-lived worker serves a few configs
            _RAY_CONTEXTS.pop(next(iter(_RAY_CONTEXTS)))
        ctx = _RAY_CONTEXTS[digest] = Context(cfg)
    save_chunk(chunk_path(Path(out), plan.index), simulate_sequence(ctx, plan))
    return plan.frames, socket.gethostname()


def _ray_chunks(cfg: SimulateConfig, digest: str, out: Path, todo: list[SequencePlan],
                executor: RayExecutor) -> Iterator[SequencePlan]:
    """Simulate the sequences `todo` as Ray tasks, yielding each as its chunk appears in `out` here."""
    args = (to_dict(cfg), digest, package_version(), os.getcwd(), str(out.resolve()))
    for i, (_, host) in executor.imap(sequence_task, [args + (p,) for p in todo],
                                      what=lambda i: f"sequence {todo[i].name}",
                                      env=dict.fromkeys(_THREAD_VARS, "1")):
        path = chunk_path(out, todo[i].index)
        if not path.is_file():
            raise InputError(f"{path}: written by a Ray worker on {host} but not found here; --out must "
                             "be a path on a filesystem every node shares")
        yield todo[i]


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    """One BLAS/OpenMP thread in this process while the block lasts, and in worker processes
    spawned in it (they read the environment at import). A sequence is simulated in one
    thread (Embree's device too), and parallelism comes from the sequences. More BLAS
    threads only spin: in one process on 2 cores they took 2.0-2.1 ms of CPU per frame
    instead of 1.46 ms, for 626-676 instead of 672-674 frames/s."""
    from threadpoolctl import threadpool_limits

    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))
    try:
        with threadpool_limits(1):
            yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _process_pool(cfg: SimulateConfig, ctx: Context, workers: int):
    """A pool of `workers` processes with `ctx` (or one built from `cfg`), one BLAS thread each.

    Where the OS can fork, the workers are forks of this process and start with its
    Context (body, sensor, clips) already built: a spawned worker spends about a
    second importing and loading before its first frame, the time of two sequences.
    Call it inside `_thread_env`.
    """
    global _WORKER
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    if "fork" in multiprocessing.get_all_start_methods():
        _WORKER = ctx
        return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                   initializer=_one_thread)
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker, initargs=(to_dict(cfg),))


def _pool_chunks(cfg: SimulateConfig, ctx: Context, out: Path, todo: list[SequencePlan],
                 workers: int) -> Iterator[SequencePlan]:
    """Simulate the sequences `todo` in `workers` processes, yielding each as its chunk is written."""
    global _WORKER
    from concurrent.futures import as_completed

    pool = _process_pool(cfg, ctx, workers)
    try:
        futures = {pool.submit(_work, str(out), p): p for p in todo}
        for fut in as_completed(futures):
            fut.result()
            yield futures[fut]
    finally:
        # Stopped early (an error, Ctrl-C): queued sequences are dropped, running ones end.
        pool.shutdown(wait=True, cancel_futures=True)
        _WORKER = None


def _chunks(cfg: SimulateConfig, ctx: Context, digest: str, out: Path, todo: list[SequencePlan], workers: int,
            executor: RayExecutor | None) -> Iterator[SequencePlan]:
    """Simulate the sequences `todo` into their chunk files (here, in `workers` processes or as
    Ray tasks), yielding each as its chunk is written."""
    if executor is not None:
        yield from _ray_chunks(cfg, digest, out, todo, executor)
        return
    with _thread_env():
        if workers > 1:
            yield from _pool_chunks(cfg, ctx, out, todo, workers)
        else:
            for plan in todo:
                save_chunk(chunk_path(out, plan.index), simulate_sequence(ctx, plan))
                yield plan


class _Arriving(Mapping):
    """The chunk files of a run by sequence index, each handed out once it is written.

    Assembly reads the chunks in sequence order through this, so it runs while later
    sequences are still being simulated instead of after the last one: with the work in
    other processes, the assembly no longer adds its own time to the run's.
    """

    def __init__(self, plans: list[SequencePlan], out: Path, todo: list[SequencePlan],
                 arriving: Iterator[SequencePlan], bar):
        self._paths = {p.index: chunk_path(out, p.index) for p in plans}
        self._waiting = {p.index for p in todo}
        self._arriving = arriving
        self._bar = bar

    def __getitem__(self, index: int) -> Path:
        path = self._paths[index]
        while index in self._waiting:
            self._take()
        return path

    def __iter__(self) -> Iterator[int]:
        return iter(self._paths)

    def __len__(self) -> int:
        return len(self._paths)

    def _take(self) -> None:
        plan = next(self._arriving)
        self._waiting.discard(plan.index)
        self._bar.update(plan.frames)

    def wait_all(self) -> None:
        while self._waiting:
            self._take()


def generate(cfg: SimulateConfig, out: str | Path, *, resume: bool = False, shard: str | None = None,
             workers: int = 1, progress: bool = True, executor: RayExecutor | None = None) -> dict:
    """Run (or continue) a simulation into `out`. Returns the summary (or the shard's manifest).

    Nothing is written until every input has been loaded and checked; `out` is locked for
    the run, and the dataset files appear together once all are written. With `executor`
    the sequences run as its tasks (`workers` is for processes on this machine only).
    """
    from tqdm import tqdm

    out = Path(out)
    part = parse_shard(shard)
    digest = input_digest(cfg)
    check_out(out, digest, part, resume)
    if (done := finished(out)) is not None:
        return done
    if executor is not None and workers > 1:
        raise InputError(f"--workers {workers}: processes on this machine; with --executor ray the "
                         "cluster's CPUs run the sequences (a local instance: --ray-cpus)")
    check_memory(cfg, workers)
    ctx = Context(cfg)
    ctx.check_motions()
    with locked(out):
        # Again under the lock: another run may have started or finished here meanwhile.
        check_out(out, digest, part, resume)
        if (done := finished(out)) is not None:
            return done
        sweep_temporaries(out)
        record_run(out, cfg, digest, part)
        plans = [p for p in plan_sequences(cfg) if p.index % part[1] == part[0]]
        todo = [p for p in plans if not chunk_path(out, p.index).is_file()]
        total = sum(p.frames for p in plans)
        workers = workers if len(todo) > 1 else 1
        arriving = _chunks(cfg, ctx, digest, out, todo, workers, executor)
        try:
            with tqdm(total=total, initial=total - sum(p.frames for p in todo), unit="frame", desc="simulate",
                      disable=not progress) as bar:
                chunks = _Arriving(plans, out, todo, arriving, bar)
                # Simulated here, the sequences come first: there is nothing to overlap with.
                if part[1] > 1 or (executor is None and workers == 1):
                    chunks.wait_all()
                if part[1] > 1:
                    return record_shard(out, digest, part, [p.index for p in plans])
                with staged(out, "assemble") as stage:
                    summary = assemble(cfg, chunks, stage)
                chunks.wait_all()
        finally:
            arriving.close()
        finish(cfg, out, digest, [out])
    return summary

