"""The same run on 1 device, on 8 (CPU) devices and on two processes gives the same losses."""

from __future__ import annotations

import json
import pathlib
import socket
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "tests" / "train_toy.py"
sys.path.insert(0, str(ROOT / "tests"))
import train_toy  # noqa: E402

ONE_VS_EIGHT = f"""
import json, sys
sys.modules.setdefault("torch", None)  # as in train_toy.py's script mode
sys.path.insert(0, {str(ROOT / 'tests')!r})
import jax, train_toy
train_toy.skip_plots()
from scemos_jax.train.loop import train
from scemos_jax.train.logging import read_metrics
assert jax.device_count() == 8, jax.devices()
out = {{}}
for n in (1, 8):
    cfg = train_toy.toy_config(total_steps=8, checkpoint_every=8)
    wd = sys.argv[1] + f"/d{{n}}"
    train(cfg, wd, train_toy.make_task(cfg), devices=jax.devices()[:n], progress=False)
    env = json.load(open(wd + "/environment.json"))
    out[n] = {{"loss": [r["loss"] for r in read_metrics(wd)], "mesh": env["mesh_shape"]}}
print(json.dumps(out))
"""


def _rel(a, b):
    return abs(a - b) / max(abs(a), 1e-12)


@pytest.mark.multiprocess
@pytest.mark.slow
def test_one_device_and_eight_devices_give_the_same_losses(tmp_path):
    env = train_toy.subprocess_env(xla_flags="--xla_force_host_platform_device_count=8")
    proc = subprocess.run([sys.executable, "-c", ONE_VS_EIGHT, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["1"]["mesh"] == {"data": 1} and out["8"]["mesh"] == {"data": 8}
    one, eight = out["1"]["loss"], out["8"]["loss"]
    assert len(one) == len(eight) == 8
    assert max(_rel(a, b) for a, b in zip(one, eight)) < 1e-4


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.multiprocess
@pytest.mark.slow
def test_two_processes_on_localhost_match_one_process(tmp_path):
    env = train_toy.subprocess_env()  # XLA_FLAGS replaced: one CPU device per process
    coord = f"127.0.0.1:{_free_port()}"
    base = [sys.executable, str(SCRIPT), str(tmp_path / "multi"), "--steps", "6",
            "--coordinator", coord, "--num-processes", "2"]
    procs = [subprocess.Popen(base + ["--process-id", str(i)], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for i in range(2)]
    single = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "single"), "--steps", "6"],
                            env=env, capture_output=True, text=True, timeout=180)
    results = [p.communicate(timeout=180) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err[-3000:]
    assert single.returncode == 0, single.stderr[-3000:]
    from scemos_jax.train.logging import read_metrics
    multi = [r["loss"] for r in read_metrics(tmp_path / "multi")]
    ref = [r["loss"] for r in read_metrics(tmp_path / "single")]
    assert len(multi) == len(ref) == 6
    assert max(_rel(a, b) for a, b in zip(ref, multi)) < 1e-4
    env_json = json.loads((tmp_path / "multi" / "environment.json").read_text())
    assert env_json["process_count"] == 2 and env_json["device_count"] == 2
    ckpt = tmp_path / "multi" / "checkpoints" / "6" / "data"
    assert sorted(p.name for p in ckpt.glob("process_*.json")) == ["process_0-of-2.json", "process_1-of-2.json"]
