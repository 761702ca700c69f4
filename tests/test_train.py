"""``train.py`` end to end on tiny budgets, the QSS warm start, and bad input.

The training runs call the script's entry point (:func:`agents.cli.main`, all that
``train.py`` runs besides turning the JAX cache on) in this process, on one track and one
number of envs, so that they share the compiled env, evaluation and DAgger programs; the
bad-input and console-script tests run the commands as subprocesses, as a user runs them. The
imitation pieces are also checked in-process: the JAX copy of a policy network must act exactly
like the torch network, and a fit to the QSS driver must bring the policy's actions to the
driver's.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # every test here trains or runs train.py

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED_DIR = ROOT / "agents" / "pretrained"
# Every training run: the seed sector on 2 envs. With sb3.yaml's n_steps of 1024 per env one
# PPO rollout is 2048 steps.
RUN_ARGS = ["--algo", "ppo", "--track", "seed_sector", "--n-envs", "2", "--eval-episodes", "1"]
RUN_ARGS += ["--no-progress-bar", "--verbose", "0"]
ROLLOUT = 2048
DEMO_EPISODES = 4  # the QSS driver's recorded episodes, in the warm start and in-process alike


def run_script(name, *args, timeout=600):
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    return subprocess.run(
        [sys.executable, str(ROOT / name), *map(str, args)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def train(*args) -> int:
    """``train.py ARGS`` in this process; its exit status."""
    from agents import cli

    return cli.main([*RUN_ARGS, *map(str, args)])


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "ppo"
    code = train("--timesteps", ROLLOUT, "--eval-freq", 0, "--checkpoint-freq", 1024, "--out", out)
    assert code == 0
    return out


def test_ppo_run_writes_model_record_and_logs(ppo_run):
    for name in ("final_model.zip", "best_model.zip", "run.json"):
        assert (ppo_run / name).stat().st_size > 0, name
    saved = sorted(p.name for p in (ppo_run / "checkpoints").glob("*_steps.zip"))
    assert saved == [f"ppo_seed_sector_seed0_{n}_steps.zip" for n in (1024, 2048)]
    assert any((ppo_run / "tb").rglob("events.out.tfevents.*"))
    rec = json.loads((ppo_run / "run.json").read_text())
    assert rec["status"] == "finished"
    assert rec["timesteps"] == ROLLOUT and rec["seed"] == 0 and rec["n_envs"] == 2
    assert rec["hyperparams"]["gamma"] == 0.999  # from agents/configs/sb3.yaml
    assert rec["last_evaluation"]["episodes"] == 1
    assert rec["last_evaluation"]["timesteps"] == ROLLOUT  # evaluated at the end
    assert not list(ppo_run.rglob("*.tmp*"))  # every file was moved into place


def test_trained_model_loads_in_evaluate(ppo_run, tmp_path):
    from agents import evaluation

    out = tmp_path / "eval"
    args = ["--policy", ppo_run / "final_model.zip", "--track", "seed_sector", "--episodes", 1]
    code = evaluation.main([*map(str, args), "--no-video", "--no-optimal", "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    driver = metrics["drivers"]["final_model"]
    assert driver["episodes"] == 1 and 0.0 <= driver["completion_rate"] <= 1.0


def test_resume_continues_from_a_checkpoint(ppo_run, tmp_path):
    ckpt = ppo_run / "checkpoints" / "ppo_seed_sector_seed0_1024_steps.zip"
    out = tmp_path / "resumed"
    code = train("--timesteps", 1024 + ROLLOUT, "--eval-freq", 0, "--checkpoint-freq", 0,
                 "--out", out, "--resume", ckpt)  # fmt: skip
    assert code == 0
    rec = json.loads((out / "run.json").read_text())
    assert rec["resumed_from"] == str(ckpt)
    # The checkpoint's steps count towards the budget: one rollout finishes it.
    assert rec["initial_timesteps"] == 1024 and rec["timesteps"] == 1024 + ROLLOUT


@pytest.fixture(scope="module")
def qss():
    """The seed sector and one QSS driver of it for every test that records the driver: the
    DAgger recording program is compiled per driver (its policy is a static argument)."""
    from f1_env.envs.qss_driver import QSSDriver
    from f1_env.track import builtin as tracks

    track = tracks.get("seed_sector")
    return track, QSSDriver(track)


def test_qss_warm_start_alone(tmp_path, qss, monkeypatch):
    """``--warm-start qss --timesteps 0``: the DAgger rounds and nothing else, with the
    fine-tuning config as the default; the fitted policy is evaluated and saved."""
    from f1_env.envs import qss_driver

    track, driver = qss

    def shared_driver(t, params=None, gains=None):
        # The run's own QSS driver of the track would be an equal one, compiled again.
        assert t.name == track.name and params is None and gains is None
        return driver

    monkeypatch.setattr(qss_driver, "QSSDriver", shared_driver)
    out = tmp_path / "warm"
    code = train("--warm-start", "qss", "--timesteps", 0, "--dagger-rounds", 2,
                 "--dagger-episodes", DEMO_EPISODES, "--out", out)  # fmt: skip
    assert code == 0
    rec = json.loads((out / "run.json").read_text())
    assert rec["args"]["config"].endswith("configs/sb3_dagger_finetune.yaml")
    assert rec["hyperparams"]["learning_rate"] == 1.0e-5  # the fine-tuning config's
    rounds = rec["warm_start"]["rounds"]
    assert [r["round"] for r in rounds] == [0, 1]
    assert rounds[1]["samples"] > rounds[0]["samples"]  # round 1 added the learner's states
    assert rec["best_evaluation"]["timesteps"] == 0  # the warm-started policy was evaluated
    assert rec["timesteps"] == 0 and rec["status"] == "finished"
    assert (out / "final_model.zip").is_file() and (out / "best_model.zip").is_file()


# --- imitation, in-process ---------------------------------------------------------------


@pytest.fixture(scope="module")
def demos(qss):
    from agents.sb3.imitation import qss_demonstrations

    track, driver = qss
    obs, act, reason, time_s = qss_demonstrations(track, driver, episodes=DEMO_EPISODES, seed=3)
    return track, driver, obs, act, reason, time_s


def _model(algo):
    import torch
    from stable_baselines3 import PPO, SAC

    from f1_env.envs.gym_env import F1LapEnv

    torch.set_num_threads(1)
    env = F1LapEnv("seed_sector", randomize_start=True)  # the training runs' evaluation env
    if algo == "sac":
        return SAC("MlpPolicy", env, device="cpu", seed=0, learning_starts=0)
    return PPO(
        "MlpPolicy",
        env,
        device="cpu",
        seed=0,
        n_steps=64,
        batch_size=64,
        policy_kwargs=dict(activation_fn=torch.nn.Tanh),
    )


def test_demonstrations_are_the_qss_drivers_laps(demos):
    from f1_env.envs import core

    _, driver, obs, act, reason, time_s = demos
    assert np.all(reason == core.REASONS.index("lap_completed"))
    assert np.all((time_s > 45.0) & (time_s < 60.0))
    assert obs.shape[1] == core.OBS_SIZE and act.shape == (obs.shape[0], 3)
    # Labels are the driver's own actions at the recorded observations.
    idx = np.random.default_rng(0).choice(obs.shape[0], 64, replace=False)
    np.testing.assert_allclose(driver.predict(obs[idx])[0], act[idx], atol=1e-5)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_jax_actor_matches_the_torch_policy(algo, demos):
    import jax.numpy as jnp

    from agents.sb3.imitation import actor_apply, actor_weights

    model = _model(algo)
    obs = demos[2][:256]
    layers, structure = actor_weights(model)
    ours = np.asarray(actor_apply(layers, structure, jnp.asarray(obs)))
    theirs, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ours, np.clip(theirs, -1, 1), atol=2e-5)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_fit_brings_the_policy_to_the_driver(algo, demos):
    from agents.sb3.imitation import fit_policy

    _, _, obs, act, _, _ = demos
    model = _model(algo)
    held_out = slice(0, 2000)
    before = np.mean((model.predict(obs[held_out], deterministic=True)[0] - act[held_out]) ** 2)
    fit_policy(model, obs[2000:], act[2000:], epochs=8)
    after = np.mean((model.predict(obs[held_out], deterministic=True)[0] - act[held_out]) ** 2)
    assert after < 0.1 * before and after < 0.02, (before, after)


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case, args, message",
    [
        ("unknown algorithm", ["--algo", "dqn"], "invalid choice"),
        ("unknown track", ["--algo", "ppo", "--track", "nordschleife"], "unknown track"),
        ("unknown yaml key", ["--algo", "ppo", "--config", "{bad_yaml}"], "unknown key(s) n_epoch"),
        ("broken yaml", ["--algo", "ppo", "--config", "{broken_yaml}"], "not valid YAML"),
        ("missing config", ["--algo", "ppo", "--config", "{tmp}/none.yaml"], "cannot read"),
        ("corrupt checkpoint", ["--algo", "ppo", "--resume", "{corrupt}"], "cannot resume"),
        ("unwritable out", ["--algo", "ppo", "--out", "{tmp}/a_file/out"], "--out"),
        (
            "warm start and resume",
            ["--algo", "ppo", "--warm-start", "qss", "--resume", "{corrupt}"],
            "exclude each other",
        ),
        ("zero timesteps", ["--algo", "sac", "--timesteps", "0"], "--timesteps must be >= 1"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, case, args, message):
    (tmp_path / "a_file").write_text("a file, not a folder")
    (tmp_path / "bad.yaml").write_text("ppo:\n  F1Lap-v0:\n    n_epoch: 3\n")
    (tmp_path / "broken.yaml").write_text("ppo: [unclosed\n")
    (tmp_path / "broken.zip").write_bytes(b"this is not a zip archive")
    args = [
        a.format(
            tmp=tmp_path,
            bad_yaml=tmp_path / "bad.yaml",
            broken_yaml=tmp_path / "broken.yaml",
            corrupt=tmp_path / "broken.zip",
        )
        for a in args
    ]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = run_script("train.py", *args, timeout=300)
    assert proc.returncode == 2, (case, proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, (case, proc.stderr)
    assert lines[0].startswith("train.py: error:") and message in lines[0], (case, lines)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


@pytest.mark.parametrize(
    "args, message",
    [
        ([], "give RUN_DIR or --refresh"),
        (["--refresh", "runs/ppo"], "give RUN_DIR or --refresh"),
        (["--refresh", "--episodes", "0"], "--episodes must be >= 1"),
    ],
)
def test_ship_bad_input_exits_2_and_leaves_the_shipped_drivers(args, message):
    shipped = {p.name: p.read_bytes() for p in PRETRAINED_DIR.glob("*.json")}
    proc = subprocess.run(
        [sys.executable, "-m", "agents.ship", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2, (args, proc.stdout, proc.stderr)
    assert message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert {p.name: p.read_bytes() for p in PRETRAINED_DIR.glob("*.json")} == shipped


@pytest.mark.parametrize(
    "script, args, message",
    [
        (
            "f1lap-train",
            ["--algo", "sac", "--backend", "jax", "--init", "."],
            "--init is for --algo ppo",
        ),
        ("f1lap-evaluate", ["--track", "nowhere"], "unknown track"),
    ],
)
def test_console_scripts_run_the_clis(tmp_path, script, args, message):
    from importlib.metadata import entry_points

    assert script in {ep.name for ep in entry_points(group="console_scripts")}
    exe = Path(sys.executable).parent / script
    proc = subprocess.run(
        [str(exe), *args, "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize(
    "sig, status, word", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated")]
)
def test_a_signal_a_gc_callback_swallowed_still_stops_training_and_saves(
    tmp_path, monkeypatch, capsys, sig, status, word
):
    """Python discards an exception raised while a garbage-collector callback runs (JAX
    registers one): a signal handled just then must still stop training at the next step,
    with a checkpoint, the record's status and the signal's exit status."""
    import gc
    import signal

    from agents import cli as train_cli
    from agents import interrupts
    from agents.sb3 import training

    def swallowing_callback(phase, info):
        if phase == "start":
            gc.callbacks.remove(swallowing_callback)
            interrupts.on_signal(getattr(signal, sig), None)  # raises; the gc discards it

    on_step = training.LapStatsCallback._on_step

    def lap_stats_then_signal(self):
        if self.num_timesteps == 64:
            gc.callbacks.append(swallowing_callback)
            gc.collect()
            assert swallowing_callback not in gc.callbacks  # the callback ran, and raised
        return on_step(self)

    monkeypatch.setattr(training.LapStatsCallback, "_on_step", lap_stats_then_signal)
    out = tmp_path / "run"
    args = ["--algo", "ppo", "--track", "seed_sector", "--timesteps", "2048"]
    args += ["--n-envs", "2", "--eval-freq", "0", "--eval-episodes", "1", "--out", str(out)]
    code = train_cli.main(args + ["--checkpoint-freq", "0", "--no-progress-bar", "--verbose", "0"])
    assert code == status
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == word and rec["timesteps"] < 2048
    saved = list((out / "checkpoints").glob("*_steps.zip"))
    assert len(saved) == 1 and f"{word}; saved" in capsys.readouterr().err
