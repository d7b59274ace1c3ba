"""Pipeline stage caching: hashes, skip on rerun, no half-finished stage."""

import json

import pytest

from lidarcap.stages import StageCache, content_hash


def test_hash_is_order_independent_and_sensitive():
    assert content_hash({"a": 1, "b": [1, 2]}) == content_hash({"b": [1, 2], "a": 1})
    assert content_hash({"a": 1}) != content_hash({"a": 2})


def test_rerun_skips_and_paths_point_to_final(tmp_path):
    cache = StageCache(tmp_path)
    calls = []

    def stage(work):
        calls.append(work)
        (work / "out.txt").write_text("x")
        return {"file": str(work / "out.txt")}

    r1 = cache.run("sim", "abc", stage, log=lambda m: None)
    r2 = cache.run("sim", "abc", stage, log=lambda m: None)
    assert len(calls) == 1 and r1 == r2
    assert (tmp_path / "sim-abc" / "out.txt").read_text() == "x"
    assert r1["file"] == str(tmp_path / "sim-abc" / "out.txt")
    assert json.loads((tmp_path / "sim-abc" / "result.json").read_text())["file"] == r1["file"]


def test_failed_stage_is_not_marked_done(tmp_path):
    cache = StageCache(tmp_path)

    def boom(work):
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        cache.run("train", "k1", boom, log=lambda m: None)
    assert not cache.done("train", "k1")
    assert not (tmp_path / "train-k1").exists()
