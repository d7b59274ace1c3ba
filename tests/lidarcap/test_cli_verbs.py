"""The command's verb tree: every verb module registered, every documented verb and
sub-verb answering `--help`, a help that loads no heavy stage, and both `-m` forms."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import lidarcap.cli
from lidarcap.cli import VERBS, main

VERB_PATHS = [
    (), ("body",), ("body", "preview"), ("body", "bake"), ("body", "info"),
    ("motions",), ("motions", "list"), ("motions", "preview"), ("motions", "convert"), ("motions", "check"),
    ("simulate",), ("simulate", "merge"),
    ("data",), ("data", "prepare"), ("data", "prepare", "lidarhuman26m"), ("data", "prepare", "kitti"),
    ("data", "prepare", "kitti-tracking"), ("data", "prepare", "waymo"), ("data", "evaluate"),
    ("data", "sensor-check"),
    ("train",), ("finetune",), ("evaluate",), ("run",), ("study",), ("export",),
]


def test_every_verb_module_is_registered():
    folder = Path(lidarcap.cli.__file__).parent
    modules = {p.stem for p in folder.glob("*.py")} - {"__init__", "__main__"}
    assert {m.__name__.rsplit(".", 1)[1] for m in VERBS} == modules


@pytest.mark.parametrize("path", VERB_PATHS, ids=lambda p: " ".join(p) or "lidarcap")
def test_verb_help(path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([*path, "--help"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith(" ".join(("usage: lidarcap",) + path))


def test_help_loads_no_heavy_stage():
    heavy = ("torch", "mujoco", "trimesh", "matplotlib", "scipy", "simulate.raycast", "train.model")
    code = ("import sys; from lidarcap.cli import build_parser; build_parser(); "
            f"print([m for m in {heavy!r} if m in sys.modules])")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"


@pytest.mark.parametrize("module", ["lidarcap", "lidarcap.cli"])
def test_module_entry_points(module):
    res = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("lidarcap-synth "), res.stderr
