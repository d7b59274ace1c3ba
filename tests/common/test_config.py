"""YAML configs: numbers as a user writes them, in files and in --set."""

from __future__ import annotations

import dataclasses

import pytest

from common.config import ConfigError, load_config, parse_overrides


@dataclasses.dataclass
class _Cfg:
    lr: float = 1.0
    name: str = "x"
    steps: int = 1


def test_exponent_without_a_dot_is_a_number_in_files_and_overrides(tmp_path):
    # PyYAML reads YAML 1.1, where 3e-4 is the string '3e-4'; configs follow YAML 1.2.
    path = tmp_path / "c.yaml"
    path.write_text("lr: 3e-4\nname: 1e\n")
    cfg = load_config(_Cfg, path)
    assert cfg.lr == pytest.approx(3e-4) and cfg.name == "1e"
    over = parse_overrides(["lr=-2.5E+3", "name=e5"])
    assert over == {"lr": -2500.0, "name": "e5"}
    assert load_config(_Cfg, path, over).lr == -2500.0


def test_float_for_an_integer_still_fails_naming_the_key(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("steps: 1e3\n")
    with pytest.raises(ConfigError, match=r"c.yaml.*steps.*integer"):
        load_config(_Cfg, path)
