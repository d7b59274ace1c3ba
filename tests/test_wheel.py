"""The built wheel, installed (not editable) in a fresh environment, simulates from any folder.

The sensor presets, the free body and the shipped CMU clips must come with the packages:
the wheel is installed into a new venv, and `lidarcap simulate` runs in an empty folder
with a config naming a preset, the free body and a CMU clip. The dependencies (torch
included) are not installed again: a .pth file puts this interpreter's site-packages on
the venv's path. A path line in a .pth file does not run the .pth files of that folder,
so the editable install's finder there stays off and our packages can only come from
the wheel (checked through their `__file__`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import venv
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = tuple(p.rstrip("*") for p in
                 tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"])
# What the wheel is built from (pyproject.toml names README.md as the long description).
SOURCES = ("pyproject.toml", "README.md", *PACKAGES)
TINY_CONFIG = """\
seed: 0
sensor: velodyne-vlp-16
body: free
motions: {kinds: ["cmu:02_01_walk"]}
subjects: {count: 1}
train: {sequences: 1, frames: 3}
test: {sequences: 0}
output: {hdf5: true, release: false, summary: true}
"""


def _run(cmd: list, cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    res = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"{' '.join(map(str, cmd))} exited {res.returncode}:\n{res.stdout}\n{res.stderr}"
    return res


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The bin folder of a fresh venv holding only the wheel, and a clean environment."""
    work = tmp_path_factory.mktemp("wheel")
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["OMP_NUM_THREADS"] = "1"
    # A copy of the sources, so that a build/ folder left in the checkout cannot feed the
    # wheel files deleted since (nor race with another build there).
    src = work / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
          "-w", work / "dist", src], work, env)
    (wheel,) = (work / "dist").glob("lidarcap_synth-*.whl")
    target = work / "venv"
    venv.create(target, with_pip=False)
    python = target / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps", "--no-index", wheel],
         work, env)
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                     work, env).stdout.strip())
    deps = dict.fromkeys(sysconfig.get_path(k) for k in ("purelib", "platlib"))
    (site / "_lidarcap_test_deps.pth").write_text("".join(f"{p}\n" for p in deps))
    return target / "bin", env


def test_packages_come_from_the_wheel(wheel_env, tmp_path):
    bin_dir, env = wheel_env
    code = "import json, importlib; print(json.dumps({p: importlib.import_module(p).__file__ for p in %r}))"
    files = json.loads(_run([bin_dir / "python", "-c", code % (PACKAGES,)], tmp_path, env).stdout)
    site = bin_dir.parent.resolve()
    for package, file in files.items():
        assert Path(file).resolve().is_relative_to(site), f"{package} imported from {file}, not the wheel"


def test_simulate_with_a_preset_from_an_empty_folder(wheel_env, tmp_path):
    bin_dir, env = wheel_env
    (tmp_path / "tiny.yaml").write_text(TINY_CONFIG)
    res = _run([bin_dir / "lidarcap", "simulate", "--config", "tiny.yaml", "--out", "out"], tmp_path, env)
    assert "train: 1 sequences, 3 frames" in res.stdout
    assert (tmp_path / "out" / "lidarcap_train.hdf5").is_file()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["splits"]["train"]["frames"] == 3
