"""Worker processes of `generate`: the parent assembles while the workers still simulate,
and a sequence that fails in a worker stops the run with its error, which then resumes
to the single-process bytes. (Forked workers inherit the monkeypatches made here.)"""

from __future__ import annotations

import json
import multiprocessing
import time

import pytest

from common.errors import InputError
from simulate import assembly, run
from simulate.chunks import chunk_path
from simulate.run import generate
from tests.simulate.test_generate import _cfg, _files, assets, single_run  # noqa: F401  (fixtures)

pytestmark = pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(),
                                reason="the workers see the test's patches only when forked")


def _patched_sequences(monkeypatch, slow: int | None = None, fail: int | None = None) -> None:
    real = run.simulate_sequence

    def patched(ctx, plan):
        if plan.index == fail:
            raise InputError(f"sequence {plan.name}: made to fail")
        if plan.index == slow:
            time.sleep(3.0)
        return real(ctx, plan)
    monkeypatch.setattr(run, "simulate_sequence", patched)


def test_assembly_starts_before_the_last_sequence_is_simulated(single_run, tmp_path, monkeypatch):
    ref, cfg, _ = single_run
    out = tmp_path / "out"
    last = 2                                   # the test sequence, assembled last
    _patched_sequences(monkeypatch, slow=last)
    first_read = []
    real_load = assembly.load_chunk

    def load(path, plan=None):
        if not first_read:
            first_read.append(chunk_path(out, last).is_file())
        return real_load(path, plan)
    monkeypatch.setattr(assembly, "load_chunk", load)
    generate(cfg, out, workers=2, progress=False)
    assert first_read == [False]               # the first chunk was read while the last was not written
    assert _files(out) == _files(ref)


def test_a_failing_worker_stops_the_run_and_the_run_resumes(single_run, tmp_path, monkeypatch):
    ref, cfg, _ = single_run
    out = tmp_path / "out"
    _patched_sequences(monkeypatch, fail=1)
    with pytest.raises(InputError, match="sequence 2: made to fail"):
        generate(cfg, out, workers=2, progress=False)
    assert not (out / "lidarcap_train.hdf5").exists() and not chunk_path(out, 1).exists()
    monkeypatch.undo()
    generate(cfg, out, resume=True, workers=2, progress=False)
    assert _files(out) == _files(ref)


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return sorted({p["num_threads"] for p in threadpool_info() if p["user_api"] in ("blas", "openmp")})


@pytest.mark.parametrize("workers", [1, 2])
def test_sequences_run_blas_single_threaded_and_the_caller_gets_its_pools_back(single_run, tmp_path, monkeypatch,
                                                                               workers):
    """Forked workers would keep the parent's multi-threaded BLAS pools, whose idle threads
    spin beside the other worker: the sequences (in this process or in workers) and the
    parent assembling beside the workers run with one thread, and the caller's pools are
    as they were afterwards."""
    from threadpoolctl import threadpool_limits

    ref, cfg, _ = single_run
    seen = tmp_path / "seen"
    seen.mkdir()
    real = run.simulate_sequence

    def recording(ctx, plan):
        (seen / f"{plan.index}.json").write_text(json.dumps(_blas_threads()))
        return real(ctx, plan)
    monkeypatch.setattr(run, "simulate_sequence", recording)
    parent_during = []
    real_load = assembly.load_chunk

    def load(path, plan=None):
        parent_during.append(_blas_threads())
        return real_load(path, plan)
    monkeypatch.setattr(assembly, "load_chunk", load)
    with threadpool_limits(2):          # what the parent has on a machine of 2 or more cores
        before = _blas_threads()
        generate(cfg, tmp_path / "out", workers=workers, progress=False)
        after = _blas_threads()
    assert before == after == [2]
    sequences = [json.loads(p.read_text()) for p in sorted(seen.iterdir())]
    assert len(sequences) == 3 and all(w == [1] for w in sequences)
    if workers > 1:
        assert parent_during and all(p == [1] for p in parent_during)
    assert _files(tmp_path / "out") == _files(ref)


def test_spawned_workers_run_blas_single_threaded(single_run, monkeypatch):
    """Without fork (macOS, Windows) the workers are spawned and build their own Context."""
    from threadpoolctl import threadpool_limits

    _, cfg, _ = single_run
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    with threadpool_limits(2), run._thread_env():
        pool = run._process_pool(cfg, None, 1)
        try:
            assert pool.submit(_blas_threads).result(timeout=120) == [1]
        finally:
            pool.shutdown()
