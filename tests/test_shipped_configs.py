"""Every shipped training, study and pipeline config loads and validates, with each
training config a study names (configs are checked before any stage runs; this checks
the ones we ship)."""

from pathlib import Path

import pytest

from common.config import load_config
from lidarcap.pipeline import load_pipeline_config
from lidarcap.runner import train_config
from lidarcap.studies import STUDIES
from train.config import load_train_config

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("path", sorted((ROOT / "configs/train").glob("*.yaml")), ids=lambda p: p.name)
def test_training_config_loads(path):
    assert load_train_config(path).epochs > 0


@pytest.mark.parametrize("path", sorted((ROOT / "configs/study").glob("*.yaml")), ids=lambda p: p.name)
def test_study_config_loads_with_its_training_configs(path, monkeypatch):
    monkeypatch.chdir(ROOT)
    kind = path.stem if path.stem in STUDIES else "ablation"
    cfg = load_config(STUDIES[kind], path)
    trains = cfg.models().values() if kind == "ablation" else [cfg.train]
    for train in trains:
        for overrides in (getattr(cfg, "variants", None) or {"": {}}).values():
            train_config("train", train, {**cfg.train_overrides, **overrides})


def test_pipeline_configs_load(monkeypatch):
    monkeypatch.chdir(ROOT)
    for path in sorted((ROOT / "configs/pipeline").glob("*.yaml")):
        assert load_pipeline_config(path).name
