"""``train.py --backend jax`` over two processes (``jax.distributed``, Gloo on the CPU): each
steps half of the env batch, and the run ends where one process with the whole batch ends."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.jaxrl.checkpoints import load_checkpoint

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "n_timesteps": 1000, "num_envs": 8, "num_steps": 8, "num_epochs": 2, "num_minibatches": 2,
    "pi_hidden": [8], "vf_hidden": [8], "episode_steps": 50, "updates_per_call": 3,
}  # fmt: skip
UPDATES = 3


def command(config: Path, out: Path, updates: int, *extra) -> list[str]:
    return [sys.executable, str(ROOT / "train.py"), "--algo", "ppo", "--backend", "jax",
            "--config", str(config), "--track", "short_circuit",
            "--timesteps", str(updates * 8 * 8), "--eval-freq", "0", "--eval-episodes", "1",
            "--checkpoint-freq", "0", "--out", str(out), *map(str, extra)]  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_both(config: Path, one: Path, two: Path, updates: int, extra) -> list[str]:
    """The run in one process into ``one`` and, at the same time, in two into ``two``;
    ``extra(folder)``: more arguments of the run into ``folder``. Returns the two processes'
    outputs."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COORD", "SLURM_"))}
    address = f"127.0.0.1:{free_port()}"
    flags = lambda i: ("--coordinator-address", address, "--num-processes", 2, "--process-id", i)
    procs = [
        subprocess.Popen(command(config, two, updates, *extra(two), *flags(i)), cwd=ROOT,
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for i in (0, 1)
    ]  # fmt: skip
    alone = subprocess.run(command(config, one, updates, *extra(one)), cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=900)  # fmt: skip
    outputs = [p.communicate(timeout=900)[0] for p in procs]
    assert alone.returncode == 0, alone.stderr[-3000:]
    for p, text in zip(procs, outputs):
        assert p.returncode == 0, text[-3000:]
    return outputs


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """(one-process run folder, two-process run folder, the two processes' outputs) of the
    same tiny config."""
    tmp = tmp_path_factory.mktemp("distributed")
    config = tmp / "tiny.yaml"
    config.write_text(yaml.safe_dump({"ppo": {"F1Lap-v0": TINY}}))
    outputs = run_both(config, tmp / "one", tmp / "two", UPDATES, lambda _: ())
    return tmp / "one", tmp / "two", outputs


def assert_same_state(one: Path, two: Path, updates: int) -> None:
    """Every array of the two runs' checkpoints (networks, optimiser, observation statistics,
    envs, keys) equal to float32 tolerance, after ``updates`` updates."""
    meta1, leaves1 = load_checkpoint(one / "checkpoint.npz")
    meta2, leaves2 = load_checkpoint(two / "checkpoint.npz")
    assert meta1["updates"] == meta2["updates"] == updates
    assert len(leaves1) == len(leaves2)
    for a, b in zip(leaves1, leaves2):
        assert a.shape == b.shape and a.dtype == b.dtype
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=2e-4, atol=2e-5)
        else:
            np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_two_processes_train_as_one_with_the_same_global_batch(runs):
    one, two, _ = runs
    assert_same_state(one, two, UPDATES)
    record = json.loads((two / "run.json").read_text())
    assert (record["status"], record["processes"], len(record["devices"])) == ("finished", 2, 2)
    assert json.loads((one / "run.json").read_text())["processes"] == 1


@pytest.mark.slow
def test_two_processes_resume_as_one_process_resumes(runs, tmp_path):
    one, two, _ = runs
    resume = lambda folder: ("--resume", (one if folder.name == "one" else two) / "checkpoint.npz")
    run_both(one.parent / "tiny.yaml", tmp_path / "one", tmp_path / "two", 2 * UPDATES, resume)
    assert_same_state(tmp_path / "one", tmp_path / "two", 2 * UPDATES)


@pytest.mark.slow
def test_only_the_first_process_writes_and_reports(runs):
    _, two, outputs = runs
    assert (two / "final_model.zip").is_file() and (two / "best_model.zip").is_file()
    assert "done:" in outputs[0] and "done:" not in outputs[1]
    assert "jax PPO on short_circuit" in outputs[0] and "jax PPO" not in outputs[1]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--num-processes", "0"], "--num-processes 0"),
        (["--num-processes", "2", "--process-id", "2"], "--process-id 2"),
        (["--num-processes", "2"], "--coordinator-address HOST:PORT"),
        (["--backend", "sb3", "--num-processes", "2"], "are for --backend jax"),
    ],
)
def test_bad_process_arguments_are_named(tmp_path, extra, message):
    args = ["--algo", "ppo", "--backend", "jax", "--track", "short_circuit", "--out", tmp_path]
    done = subprocess.run([sys.executable, str(ROOT / "train.py"), *map(str, args), *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 2 and message in done.stderr, done.stderr[-2000:]
