"""examples/: the planner package installs and runs from outside the repository.

The package goes into a temporary venv that sees this interpreter's packages
(jet-mj included) through a ``.pth`` file, so the entry point is registered by
a real installation and the project's own environment is left as it was.
"""

from __future__ import annotations

import json
import os
import subprocess
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="module")
def example_env(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    """(python of a venv with my_planner installed, a folder outside the repo, env)."""
    base = tmp_path_factory.mktemp("examples")
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; "
                           "print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    ours = sysconfig.get_paths()["purelib"]
    Path(site, "_jet_mj_base.pth").write_text(f"import site; site.addsitedir({ours!r})\n")
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "-q",
                    str(EXAMPLES / "my_planner")], check=True, timeout=600)
    # The console script as pip writes it for jet-mj's [project.scripts], on this venv.
    exe = env_dir / "bin" / "jet-mj"
    exe.write_text(f"#!{py}\nimport sys\nfrom jet_mj.cli import main\nsys.exit(main())\n")
    exe.chmod(0o755)
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.setdefault("MUJOCO_GL", "egl")
    return py, elsewhere, env


def _jet_mj(example_env: tuple[Path, Path, dict], *args: str) -> subprocess.CompletedProcess:
    py, cwd, env = example_env
    return subprocess.run([str(py.parent / "jet-mj"), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_the_example_is_installed_outside_the_repository(example_env) -> None:
    py, cwd, env = example_env
    where = subprocess.run([str(py), "-c", "import my_planner.planner as m; print(m.__file__)"],
                           cwd=cwd, env=env, capture_output=True, text=True, check=True)
    assert str(ROOT) not in where.stdout, where.stdout
    assert not cwd.resolve().is_relative_to(ROOT)


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["my_planner", "my_planner.planner:MyPlanner"])
def test_run_names_the_example_planner(example_env, spec: str) -> None:
    out = f"run-{spec.replace(':', '_')}"
    done = _jet_mj(example_env, "run", "paper-multi", "--planner", spec, "--duration", "2",
                   "--quiet", "--no-rerun", "--out", out)
    assert done.returncode == 0, done.stderr
    folder = example_env[1] / out
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["planner"] == "my_planner" and metrics["duration_s"] == 2.0
    assert f'name = "{spec}"' in (folder / "scenario.toml").read_text()


@pytest.mark.slow
def test_montecarlo_sets_the_example_beside_jet(example_env) -> None:
    done = _jet_mj(example_env, "montecarlo", "paper-multi", "--planner", "jet", "--planner",
                   "my_planner", "--runs", "2", "--duration", "2", "--quiet", "--out", "mc")
    assert done.returncode == 0, done.stderr
    summary = json.loads((example_env[1] / "mc" / "summary.json").read_text())
    rows = summary["planners"]
    assert set(rows) == {"jet", "my_planner"}
    assert all(row["runs"] == 2 and row["errors"] == 0 for row in rows.values()), rows


@pytest.mark.slow
@pytest.mark.parametrize(("spec", "reason"), [
    ("my_planner.planner:NoSuchPlanner", "has no attribute 'NoSuchPlanner'"),
    ("my_planner.nowhere:MyPlanner", "module 'my_planner.nowhere' not found"),
    ("my_planer", "did you mean 'my_planner'"),
])
def test_a_bad_spec_is_exit_2_with_one_line(example_env, spec: str, reason: str) -> None:
    done = _jet_mj(example_env, "run", "paper-multi", "--planner", spec, "--duration", "1",
                   "--quiet", "--no-rerun", "--out", "bad")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and repr(spec) in lines[0] and reason in lines[0], done.stderr
    assert "Traceback" not in done.stderr


@pytest.mark.slow
def test_step_by_step_drives_an_episode(example_env) -> None:
    py, cwd, env = example_env
    done = subprocess.run([str(py), str(EXAMPLES / "step_by_step.py"), "--planner", "my_planner",
                           "--duration", "2", "--every", "1", "--hold-every", "7"],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("paper-multi: 5 robots, 3 OIs, planner my_planner, 20 steps")
    steps = [line for line in lines if line.startswith("t=")]
    assert len(steps) == 20 and lines[-1].startswith("done: ")
    held = [k for k, line in enumerate(steps) if "'held'" in line]
    assert held == [6, 13], held  # the plans given to Episode.step


def test_the_example_planner_is_about_sixty_lines() -> None:
    text = (EXAMPLES / "my_planner" / "my_planner" / "planner.py").read_text()
    code = [line for line in text.splitlines() if line.strip()]
    assert len(code) <= 80, len(code)
    assert "jet_mj.planning.base" in text
