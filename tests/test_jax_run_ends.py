"""How a JAX training run ends: the budget is exact (the last chunk cut to fit, the learning
rate's schedule ending with it), and a run that finishes, is signalled at any moment or fails
leaves a run folder whose models load, whose checkpoint is its last state and whose
``run.json`` says how it ended; every interrupted run resumes to its budget.

The runs use a tiny network and budget (a few seconds of training each, most of a run's time
is compilation, shared through the persistent cache). ``F1LAP_SIGNAL_TRIALS`` sets how many
runs the signal test interrupts (2 by default, a SIGINT while training and a SIGTERM while
compiling; each takes about a minute)."""

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from agents.jaxrl import budget as jax_budget
from agents.jaxrl import ppo as ppo_jax
from agents.jaxrl import run as jax_run

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "num_envs": 8, "num_steps": 8, "num_epochs": 1, "num_minibatches": 2, "pi_hidden": [8],
    "vf_hidden": [8], "episode_steps": 50, "updates_per_call": 4,
}  # fmt: skip
STEPS_PER_UPDATE = 8 * 8  # num_envs x num_steps


def tiny_config(folder: Path, **changes) -> Path:
    import yaml

    path = folder / "tiny.yaml"
    entry = {"n_timesteps": 1000, **TINY, **changes}
    path.write_text(yaml.safe_dump({"ppo": {"F1Lap-v0": entry}}))
    return path


def train(*args, timeout=600):
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *map(str, args)],
        cwd=ROOT, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


def run_in_process(config, out, timesteps, resume=None):
    return jax_run.run(
        track_name="short_circuit", config_path=config, out=out, seeds=[0],
        timesteps=timesteps, eval_freq=10**9, eval_episodes=1, eval_seed=0,
        checkpoint_freq=0, resume=resume, args_record={}, versions={}, verbose=0,
    )  # fmt: skip


def checkpoint_updates(folder: Path) -> int:
    from agents.jaxrl.checkpoints import load_checkpoint

    meta, _ = load_checkpoint(folder / "checkpoint.npz")
    return int(meta["updates"])


def assert_models_load(folder: Path) -> None:
    from stable_baselines3 import PPO

    for name in ("final_model.zip", "best_model.zip"):
        PPO.load(folder / name, device="cpu")


# --- The budget --------------------------------------------------------------------------


def test_budget_is_whole_updates_and_the_last_chunk_is_cut_to_fit():
    cfg = ppo_jax.PPOConfig(num_envs=8, num_steps=8, num_minibatches=1, updates_per_call=4)
    assert jax_budget.updates_for(640, cfg) == 10
    b = jax_budget.Budget(10, 64, 4)
    assert b.chunks() == [4, 4, 2] and b.total_timesteps == 640
    assert jax_budget.Budget(10, 64, 4, start_update=8).chunks() == [2]
    assert jax_budget.Budget(8, 64, 4).chunks() == [4, 4]
    with pytest.raises(
        jax_budget.BudgetError, match=r"--timesteps 1000: .* 64 env steps .*960 or 1024"
    ):
        jax_budget.updates_for(1000, cfg)
    with pytest.raises(jax_budget.BudgetError, match=r"nearest budget that is: 64$"):
        jax_budget.updates_for(10, cfg)
    assert jax_budget.updates_within(1000, cfg) == 15  # a config's budget: the whole updates in it
    with pytest.raises(jax_budget.BudgetError, match="n_timesteps 10: less than one update of 64"):
        jax_budget.updates_within(10, cfg)


@pytest.mark.slow
def test_a_run_trains_exactly_its_budget_and_its_learning_rate_ends_there(tmp_path):
    import jax
    import optax

    from agents.jaxrl.checkpoints import load_checkpoint, restore
    from f1_env.envs import core
    from f1_env.track import builtin as tracks

    config = tiny_config(tmp_path)
    rec = run_in_process(config, tmp_path / "a", 10 * STEPS_PER_UPDATE)  # chunks 4, 4, 2
    assert rec["status"] == "finished" and rec["timesteps"] == rec["total_timesteps"] == 640
    assert checkpoint_updates(tmp_path / "a") == 10
    rec = run_in_process(
        config, tmp_path / "b", 13 * STEPS_PER_UPDATE, tmp_path / "a" / "checkpoint.npz"
    )
    assert rec["status"] == "finished" and rec["timesteps"] == 13 * STEPS_PER_UPDATE
    # The schedule's count is every gradient step of the 13 updates: the rate is 0 there and
    # was not before.
    cfg = jax_run.load_config(config)[0]
    params = core.make_params(tracks.get("short_circuit"))
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(1))
    template = jax.eval_shape(ppo_jax.make_init(cfg, params, 13), keys)
    _, leaves = load_checkpoint(tmp_path / "b" / "checkpoint.npz")
    state = restore(template, leaves)
    counts = [
        int(s.count[0])
        for s in jax.tree_util.tree_leaves(
            state.opt_state, is_leaf=lambda x: isinstance(x, optax.ScaleByScheduleState)
        )
        if isinstance(s, optax.ScaleByScheduleState)
    ]
    n_grad = 13 * cfg.num_epochs * cfg.num_minibatches
    schedule = optax.linear_schedule(cfg.learning_rate, 0.0, n_grad)
    assert counts == [n_grad] and int(state.update[0]) == 13
    assert float(schedule(n_grad - 1)) > 0.0 and float(schedule(n_grad)) == 0.0


@pytest.mark.parametrize(
    "args, message",
    [
        (["--timesteps", 1000], "--timesteps 1000: a run trains whole updates of 64 env steps"),
        (["--timesteps", 1000], "the nearest budget that is: 960 or 1024"),
        (
            ["--timesteps", 640, "--seeds", -1],
            "seed -1 (--seeds, --seed): must be an integer in [0,",
        ),
        (["--timesteps", 640, "--out", "/proc/x"], "--out /proc/x: cannot create"),
    ],
)
def test_bad_budget_seed_and_out_exit_2_with_one_line(tmp_path, args, message):
    if "--out" not in args:
        args = [*args, "--out", tmp_path / "out"]
    proc = train("--algo", "ppo", "--backend", "jax", "--config", tiny_config(tmp_path), *args,
                 timeout=300)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


# --- Failures ----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_failure_between_chunks_saves_the_last_state_and_says_so(tmp_path, monkeypatch):
    made = ppo_jax.make_train_chunk
    calls = []

    def failing(*args, **kwargs):
        real = made(*args, **kwargs)

        def chunk(state):
            calls.append(1)
            if len(calls) == 2:
                raise RuntimeError("disk on fire")
            return real(state)

        return chunk

    monkeypatch.setattr(ppo_jax, "make_train_chunk", failing)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="disk on fire"):
        run_in_process(tiny_config(tmp_path), out, 12 * STEPS_PER_UPDATE)
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "failed" and rec["error"] == "RuntimeError: disk on fire"
    assert rec["timesteps"] == 4 * STEPS_PER_UPDATE and checkpoint_updates(out) == 4
    from stable_baselines3 import PPO

    PPO.load(out / "final_model.zip", device="cpu")


@pytest.mark.slow
def test_a_failure_after_the_state_was_donated_saves_nothing_of_it(tmp_path, monkeypatch):
    made = ppo_jax.make_train_chunk

    def failing(*args, **kwargs):
        real = made(*args, **kwargs)

        def chunk(state):
            real(state)  # the input state is donated: gone
            raise RuntimeError("lost in the chunk")

        return chunk

    monkeypatch.setattr(ppo_jax, "make_train_chunk", failing)
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="lost in the chunk"):
        run_in_process(tiny_config(tmp_path), out, 8 * STEPS_PER_UPDATE)
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "failed" and "state was lost" in rec["state_lost"]
    assert not (out / "final_model.zip").exists()


# --- Signals -----------------------------------------------------------------------------


def start_run(config, out, timesteps, *extra, eval_freq=10**8):
    return subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), "--algo", "ppo", "--backend", "jax",
         "--config", str(config), "--track", "short_circuit", "--timesteps", str(timesteps),
         "--eval-freq", str(eval_freq), "--eval-episodes", "1", "--checkpoint-freq", "0",
         "--verbose", "1", "--out", str(out), *map(str, extra)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=as_from_a_terminal,
    )  # fmt: skip


def as_from_a_terminal() -> None:
    """SIGINT handled as in a run started from a terminal: a shell without job control starts
    background commands (a suite run with ``&``) with SIGINT ignored, which they inherit."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for_record(proc, out: Path, timeout_s: float = 300.0) -> bool:
    """Whether the run wrote its first run.json before it ended."""
    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        if (out / "run.json").exists():
            return True
        time.sleep(0.05)
    return (out / "run.json").exists()


def wait_for_training(proc, timeout_s: float = 600.0) -> bool:
    """Whether the run reported its first evaluation (after its first chunk) before it ended;
    the rest of its output is read on in the background."""
    seen = threading.Event()

    def read():
        for line in proc.stdout:
            if line.startswith("seed "):
                seen.set()

    threading.Thread(target=read, daemon=True).start()
    return seen.wait(timeout_s)


@pytest.mark.slow
def test_signals_at_random_moments_leave_consistent_runs_that_resume(tmp_path):
    """Each trial signals a run (SIGINT and SIGTERM in turn) at a random moment: the
    second and every fourth after it while it compiles, the others while it trains (30
    chunks of 20 updates, evaluated after each, about a second per chunk here, so the signal
    lands before the end). The run exits with the signal's status, both models load, the
    checkpoint holds the updates run.json reports, and a resume trains to the budget."""
    trials = int(os.environ.get("F1LAP_SIGNAL_TRIALS", 2))
    config = tiny_config(tmp_path, num_envs=32, num_steps=16, updates_per_call=20)
    per_update = 32 * 16
    budget = 600 * per_update  # 30 chunks: longer than the latest signal
    rng = random.Random(0)
    outcomes = []
    for k in range(trials):
        sig = (signal.SIGINT, signal.SIGTERM)[k % 2]
        out = tmp_path / f"run_{k}"
        proc = start_run(config, out, budget, eval_freq=1)
        if k % 4 == 1:
            assert wait_for_record(proc, out), proc.communicate()[1][-2000:]
            time.sleep(rng.uniform(0.0, 5.0))
        else:
            assert wait_for_training(proc), proc.communicate()[1][-2000:]
            time.sleep(rng.uniform(0.0, 9.0))
        proc.send_signal(sig)
        err = proc.stderr.read()
        proc.wait(timeout=600)
        rec = json.loads((out / "run.json").read_text())
        # The signal came after the last chunk (the run finished), or once the run had ended
        # and given the signals back (the process then ends by the signal's default action).
        if proc.returncode in (0, -sig):
            assert rec["status"] == "finished" and rec["timesteps"] == budget, err[-2000:]
            outcomes.append("finished")
            print(f"trial {k}: finished before the signal", flush=True)
            continue
        word = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}[sig]
        assert proc.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143}[sig], err[-2000:]
        assert rec["status"] == word and rec["timesteps"] < budget
        updates = checkpoint_updates(out)
        assert updates * per_update == rec["timesteps"]
        assert rec["evaluations"][-1]["timesteps"] == rec["timesteps"]
        assert_models_load(out)
        assert "Traceback" not in err, err[-2000:]
        resumed = tmp_path / f"resumed_{k}"
        proc = start_run(config, resumed, budget, "--resume", out / "checkpoint.npz")
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-2000:]
        rec = json.loads((resumed / "run.json").read_text())
        assert rec["status"] == "finished" and rec["timesteps"] == budget
        assert_models_load(resumed)
        outcomes.append(f"{word} at {updates} updates")
        print(f"trial {k}: {outcomes[-1]}, resumed to {budget}", flush=True)
    print(outcomes)
    assert sum(o != "finished" for o in outcomes) >= trials // 2, outcomes


@pytest.mark.slow
def test_a_second_signal_ends_the_run_at_once(tmp_path):
    config = tiny_config(tmp_path, updates_per_call=50)
    out = tmp_path / "run"
    proc = start_run(config, out, 40000 * STEPS_PER_UPDATE, eval_freq=1)
    assert wait_for_training(proc)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    started = time.time()
    err = proc.stderr.read()  # to the end: the process is gone
    proc.wait(timeout=60)
    assert proc.returncode in (-signal.SIGTERM, -signal.SIGINT), err[-2000:]
    assert time.time() - started < 10.0
    assert "signal again to stop at once" in err
