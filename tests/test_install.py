"""The package as a user gets it from a plain `pip install` (a wheel, not editable), run from a
folder that is not the repository: the shipped experiment configs must be found by name.

The wheel is built and installed into a fresh virtual environment without its dependencies; a
`.pth` line lends it the test environment's installed libraries (a plain path line adds that
folder to sys.path without running its `.pth` files, so the editable checkout stays out of it).
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig
import venv

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

pytestmark = [pytest.mark.slow, pytest.mark.multiprocess]


def _run(cmd, cwd, env=None, timeout=600):
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("install")
    # Built from a copy: setuptools keeps a build/ folder beside the sources, stale between builds.
    source = tmp / "source"
    source.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, source / name)
    for name in ("src", "experiments"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    probe = source / "src" / "scemos_jax" / "weights" / "probe"  # a shipped release (its files' contents do not matter)
    for rel in ("weights.json", "planner.safetensors", "a1/stats.npz"):
        (probe / rel).parent.mkdir(parents=True, exist_ok=True)
        (probe / rel).write_text("{}")
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"),
          str(source)], cwd=tmp)
    [wheel] = list((tmp / "dist").glob("scemos_jax-*.whl"))
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", str(wheel)], cwd=tmp)
    site = pathlib.Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             cwd=tmp).strip())
    (site / "zz_test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return env_dir, tmp


def test_wheel_ships_the_experiment_configs_and_runs_from_another_folder(installed):
    env_dir, tmp = installed
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    where = _run([str(env_dir / "bin" / "python"), "-c",
                  "import scemos_jax, scemos_jax.configs as c; print(scemos_jax.__file__); "
                  "print(c.config_path('tokenizer')); print(c.config_path('experiments/scemos.py'))"], cwd=elsewhere, env=env)
    package_file, tokenizer, scemos = where.split()
    assert str(env_dir) in package_file and str(ROOT) not in package_file  # the wheel, not the checkout
    assert str(env_dir) in tokenizer and str(env_dir) in scemos

    scemos_cli = str(env_dir / "bin" / "scemos")
    _run([scemos_cli, "synth", "--out", "ds", "--scenes", "2", "--seed", "1"], cwd=elsewhere, env=env)
    _run([scemos_cli, "prepare", "--config", "tokenizer:tiny", "--config.data.root=ds"], cwd=elsewhere, env=env)
    _run([scemos_cli, "train", "--config", "tokenizer:tiny", "--workdir", "w", "--config.data.root=ds",
          "--config.total_steps=2", "--config.log_every=1"], cwd=elsewhere, env=env)
    assert (elsewhere / "w" / "metrics.jsonl").is_file()
    assert any((elsewhere / "w" / "checkpoints").iterdir())


def test_wheel_ships_the_weight_releases(installed):
    env_dir, tmp = installed
    where = _run([str(env_dir / "bin" / "python"), "-c",
                  "from scemos_jax.generate.weights import resolve; print(resolve('probe'))"], cwd=tmp)
    release = pathlib.Path(where.strip())
    assert str(env_dir) in str(release)
    assert sorted(str(p.relative_to(release)) for p in release.rglob("*") if p.is_file()) == \
        ["a1/stats.npz", "planner.safetensors", "weights.json"]
