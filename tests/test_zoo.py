"""rl-baselines3-zoo on F1Lap: the shipped hyperparameters (``agents/zoo/*.yml``) and a tiny
train + enjoy through the zoo's own command lines, whose zip loads under plain SB3."""

import inspect
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
ZOO = ROOT / "agents" / "zoo"
ENV_IDS = ("F1Lap-v0", "F1LapCommands-v0")
# Keys of a zoo entry that configure the run, not the algorithm's constructor.
ZOO_KEYS = {"n_envs", "n_timesteps", "env_kwargs", "normalize", "env_wrapper", "callback"}
ZOO_KEYS |= {"vec_env_wrapper", "frame_stack"}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_zoo_hyperparameters_name_real_arguments(algo):
    """Every entry's keys are the zoo's or the SB3 algorithm's, and its env_kwargs are
    keywords of the env (or of gymnasium.make)."""
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC

    import f1_env
    from f1_env.envs import wrappers

    conf = yaml.safe_load((ZOO / f"{algo}.yml").read_text())
    assert set(conf) == set(ENV_IDS)
    cls = {"ppo": PPO, "sac": SAC}[algo]
    sb3_args = set(inspect.signature(cls).parameters)
    env_args = set(inspect.signature(f1_env.F1LapEnv).parameters) | {"max_episode_steps"}
    for env_id, entry in conf.items():
        assert set(entry) - ZOO_KEYS <= sb3_args, env_id
        assert isinstance(entry["policy_kwargs"], str)  # the zoo evaluates it
        kwargs = set(entry.get("env_kwargs", {}))
        if gym.spec(env_id).entry_point == wrappers.ENTRY_POINT:
            kwargs -= {"action_repeat"}
        assert kwargs <= env_args, env_id


# Both zoo commands in one interpreter, each as ``python -m rl_zoo3.<command> ARGS`` runs it:
# one start-up (torch, SB3, JAX) and one compile of the env instead of two.
ZOO_COMMANDS = """
import json, runpy, sys
for argv in json.loads(sys.argv[1]):
    sys.argv = argv
    print("### " + argv[0], flush=True)
    runpy.run_module(argv[0], run_name="__main__", alter_sys=True)
"""


def _zoo(*commands: tuple[str, list[str]], cwd: Path) -> dict[str, str]:
    """Run ``rl_zoo3.<module> ARGS`` for each (module, ARGS) in turn; their stdout by module."""
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    argvs = [[f"rl_zoo3.{module}", *args] for module, args in commands]
    proc = subprocess.run(
        [sys.executable, "-c", ZOO_COMMANDS, json.dumps(argvs)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    parts = proc.stdout.split("### rl_zoo3.")[1:]
    assert [p.split("\n", 1)[0] for p in parts] == [m for m, _ in commands]
    return {p.split("\n", 1)[0]: p for p in parts}


@pytest.mark.slow
def test_zoo_train_and_enjoy_ppo_commands(tmp_path):
    """A few hundred decisions of PPO on F1LapCommands-v0 through ``rl_zoo3.train`` with the
    shipped conf file, then ``rl_zoo3.enjoy``; the zip drives the env under plain PPO.load."""
    pytest.importorskip("rl_zoo3")
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import PPO

    env_id = "F1LapCommands-v0"
    common = ["--algo", "ppo", "--env", env_id, "--gym-packages", "f1_env"]
    train = [*common, "--conf-file", str(ZOO / "ppo.yml"), "-n", "256"]
    train += ["--hyperparams", "n_envs:2", "n_steps:128", "batch_size:64", "--eval-freq", "-1"]
    train += ["--seed", "0", "--num-threads", "1", "--log-folder", str(tmp_path)]
    enjoy = [*common, "-f", str(tmp_path), "--no-render", "-n", "120"]
    out = _zoo(("train", train), ("enjoy", enjoy), cwd=tmp_path)
    assert "'start': 'anywhere'" in out["train"]  # the conf file's env_kwargs reached the env
    assert "Episode Reward" in out["enjoy"]  # an episode ended within 120 decisions

    zip_path = tmp_path / "ppo" / f"{env_id}_1" / f"{env_id}.zip"
    assert zip_path.is_file()
    model = PPO.load(zip_path, device="cpu")
    env = gym.make(env_id, start="anywhere", max_episode_steps=5)
    assert model.observation_space == env.observation_space
    assert model.action_space == env.action_space
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        assert np.isfinite(reward)
        if terminated or truncated:
            break
    env.close()
