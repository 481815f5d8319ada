"""The wheel carries the models and scenarios: install it into a fresh venv and run it."""

from __future__ import annotations

import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_installs_and_runs_from_another_folder(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist),
                    str(ROOT)], check=True, timeout=600)
    wheels = list(dist.glob("jet_mj-*.whl"))
    assert len(wheels) == 1
    with zipfile.ZipFile(wheels[0]) as whl:
        names = whl.namelist()
    assert "jet_mj/py.typed" in names  # PEP 561: type checkers use the package's hints
    assert any(n.endswith("/licenses/LICENSE") or n.endswith("/LICENSE") for n in names)

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheels[0])], check=True,
                   timeout=1200)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    exe = env_dir / "bin" / "jet-mj"
    listing = subprocess.run([str(exe), "scenarios"], cwd=elsewhere, env=env,
                             capture_output=True, text=True, timeout=120)
    assert listing.returncode == 0, listing.stderr
    assert "paper-multi" in listing.stdout and "paper-single" in listing.stdout

    run = subprocess.run([str(exe), "run", "paper-multi", "--duration", "1", "--no-rerun",
                          "--quiet", "--out", "o"], cwd=elsewhere, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert (elsewhere / "o" / "metrics.json").is_file()
    # The installed package must not be reading the checkout.
    where = subprocess.run([str(py), "-c", "import jet_mj.paths as p; print(p.models_dir())"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, timeout=60)
    assert str(env_dir) in where.stdout, where.stdout
