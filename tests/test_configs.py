"""The trainers' hyperparameter files and their one loader (agents.configs): every shipped file
loads, overrides merge onto their base, and a bad key is named with the file that set it."""

import json
from pathlib import Path

import pytest

from agents import configs
from agents.drivers import PRETRAINED_DIR

ROOT = Path(__file__).resolve().parents[1]
JAX_FILES = sorted(p.name for p in configs.DIR.glob("*.yaml") if not p.name.startswith("sb3"))


def _config_class(algo):
    from agents.jaxrl import run

    return run.config_class(algo)


@pytest.mark.parametrize("name", JAX_FILES)
def test_every_jax_file_loads(name):
    algo = "sac" if name.startswith("sac") else "ppo"
    cfg, env_kwargs, n_timesteps = configs.load_jax(configs.DIR / name, _config_class(algo), algo)
    assert n_timesteps > 0 and isinstance(env_kwargs, dict)
    assert isinstance(cfg.pi_hidden, tuple)  # lists become the fields' tuples


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("name", ["sb3.yaml", "sb3_dagger_finetune.yaml"])
def test_every_sb3_file_loads(name, algo):
    from agents.sb3 import training

    cfg = training.load_hyperparams(configs.DIR / name, algo)
    assert cfg.n_envs == 8 and cfg.model_kwargs["policy"] == "MlpPolicy"


def test_an_override_is_its_base_with_its_keys_on_top():
    from agents.sb3 import training

    base = training.load_hyperparams(configs.DIR / "sb3.yaml", "ppo")
    fine = training.load_hyperparams(configs.DIR / "sb3_dagger_finetune.yaml", "ppo")
    assert fine.initial_action is None and base.initial_action == (0.0, 0.0, -1.0)
    # nested mappings merge key by key
    assert fine.model_kwargs["policy_kwargs"]["log_std_init"] == -3.5
    assert fine.model_kwargs["policy_kwargs"]["net_arch"] == {"pi": [256, 256], "vf": [256, 256]}
    entry = configs.read(configs.DIR / "ppo_any_track.yaml", "ppo")
    assert entry.values["env_kwargs"]["off_track_margin_m"] == -1.0  # from ppo_seed_sector.yaml
    assert entry.values["env_kwargs"]["start"] == "anywhere"  # from ppo.yaml
    assert entry.sources["env_kwargs.start"].name == "ppo.yaml"
    assert entry.sources["train_tracks"].name == "ppo_any_track.yaml"


def test_a_bad_key_is_named_with_the_file_that_set_it(tmp_path):
    base = tmp_path / "base.yaml"
    base.write_text("ppo:\n  F1Lap-v0:\n    learning_rate: 3e-4\n")
    (tmp_path / "top.yaml").write_text("ppo:\n  F1Lap-v0:\n    base: base.yaml\n    gamma: 0.99\n")
    with pytest.raises(configs.ConfigError) as err:
        configs.load_jax(tmp_path / "top.yaml", _config_class("ppo"), "ppo")
    message = str(err.value)
    assert message.startswith(f"{base}: ppo / F1Lap-v0: learning_rate = '3e-4'"), message
    assert "\n" not in message

    (tmp_path / "top.yaml").write_text("ppo:\n  F1Lap-v0:\n    base: base.yaml\n    gama: 0.99\n")
    unknown = r"top\.yaml: ppo / F1Lap-v0: unknown key\(s\) gama"
    with pytest.raises(configs.ConfigError, match=unknown):
        configs.load_jax(tmp_path / "top.yaml", _config_class("ppo"), "ppo")

    (tmp_path / "top.yaml").write_text("ppo:\n  F1Lap-v0:\n    gamma: 1.5\n")
    with pytest.raises(configs.ConfigError, match=r"top\.yaml: ppo / F1Lap-v0: gamma = 1.5"):
        configs.load_jax(tmp_path / "top.yaml", _config_class("ppo"), "ppo")


@pytest.mark.parametrize(
    "text, message",
    [
        ("ppo:\n  F1Lap-v0:\n    base: loop.yaml\n", "without cycles"),
        ("ppo:\n  F1Lap-v0:\n    base: none.yaml\n", "no such file beside it"),
        ("ppo: [unclosed\n", "not valid YAML"),
        ("dqn:\n  F1Lap-v0: {}\n", "unknown algorithm key(s) dqn"),
        ("sac:\n  F1Lap-v0: {}\n", "no 'ppo: F1Lap-v0:' entry"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, text, message):
    path = tmp_path / "loop.yaml"
    path.write_text(text)
    with pytest.raises(configs.ConfigError) as err:
        configs.read(path, "ppo")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_every_shipped_model_records_the_config_named_after_it():
    for record in sorted(PRETRAINED_DIR.glob("*.json")):
        config = json.loads(record.read_text())["config"]
        assert config == f"agents/configs/{record.stem}.yaml", record
        assert (ROOT / config).is_file()


def test_a_run_record_from_before_the_interfaces_still_loads():
    from agents.jaxrl.ppo import PPOConfig

    cfg = configs.from_record(PPOConfig, {"driver": "qss", "pi_hidden": [32, 32]})
    assert cfg.interface == "qss_commands" and cfg.pi_hidden == (32, 32)
