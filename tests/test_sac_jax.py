"""The JAX SAC backend: the squashed Gaussian and the soft Bellman target against independent
derivations, the replay buffer, the critics' warm-up, the SB3 export, and ``train.py
--backend jax --algo sac`` end to end on a tiny budget."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.jaxrl import sac as sac_jax
from f1_env.envs import core
from f1_env.track import builtin as tracks
from tests.test_ppo_jax import train

TINY = sac_jax.SACConfig(num_envs=8, gradient_steps=2, batch_size=16, buffer_size=64,
                         learning_starts=16, pi_hidden=(16, 16), qf_hidden=(16, 16),
                         updates_per_call=4)  # fmt: skip


def perturbed(net, scale=0.3):
    """Non-trivial weights (the fresh heads are nearly zero)."""
    return jax.tree_util.tree_map(
        lambda x: x + scale * jax.random.normal(jax.random.PRNGKey(x.size), x.shape), net
    )


def test_squashed_gaussian_log_prob_matches_torch_distributions():
    import torch
    from torch.distributions import Normal, TanhTransform, TransformedDistribution

    net = perturbed(sac_jax.init_networks(jax.random.PRNGKey(0), TINY))
    x = jax.random.normal(jax.random.PRNGKey(1), (200, core.OBS_SIZE))
    key = jax.random.PRNGKey(2)
    action, logp = sac_jax.sample_action(net["actor"], x, key)
    mean, log_std = sac_jax.actor_dist(net["actor"], x)
    dist = TransformedDistribution(
        Normal(torch.tensor(np.asarray(mean)), torch.tensor(np.exp(np.asarray(log_std)))),
        [TanhTransform()],
    )
    a = torch.as_tensor(np.asarray(action), dtype=torch.float64).clamp(-1 + 1e-6, 1 - 1e-6)
    expected = dist.log_prob(a.float()).sum(-1).numpy()
    keep = np.abs(np.asarray(action)).max(-1) < 0.99  # torch's atanh loses digits at +-1
    assert keep.sum() > 100
    np.testing.assert_allclose(np.asarray(logp)[keep], expected[keep], rtol=2e-3, atol=2e-3)
    assert np.all(np.abs(np.asarray(action)) < 1.0)


def test_critic_loss_is_the_soft_bellman_error_of_a_hand_computed_batch():
    cfg = dataclasses.replace(TINY, gamma=0.9)
    net = perturbed(sac_jax.init_networks(jax.random.PRNGKey(3), cfg))
    net["log_alpha"] = jnp.log(0.2)
    rng = np.random.default_rng(0)
    batch = dict(obs=jnp.asarray(rng.normal(size=(4, core.OBS_SIZE)), jnp.float32),
                 action=jnp.asarray(rng.uniform(-1, 1, (4, 3)), jnp.float32),
                 reward=jnp.array([1.0, -0.5, 0.0, 2.0]),
                 next_obs=jnp.asarray(rng.normal(size=(4, core.OBS_SIZE)), jnp.float32),
                 terminal=jnp.array([0.0, 1.0, 0.0, 0.0]))  # fmt: skip
    key = jax.random.PRNGKey(4)
    loss, q1 = sac_jax.critic_loss(net, batch, key, cfg)

    def relu_mlp(layers, x):  # a NumPy re-derivation of the MLPs
        for i, layer in enumerate(layers):
            x = x @ np.asarray(layer["w"]) + np.asarray(layer["b"])
            x = np.maximum(x, 0) if i < len(layers) - 1 else x
        return x[:, 0]

    a_next, logp_next = (
        np.asarray(v) for v in sac_jax.sample_action(net["actor"], batch["next_obs"], key)
    )
    xa_next = np.concatenate([np.asarray(batch["next_obs"]), a_next], 1)
    q_next = np.minimum(*(relu_mlp(t, xa_next) for t in net["targets"]))
    target = np.asarray(batch["reward"]) + 0.9 * (1 - np.asarray(batch["terminal"])) * (
        q_next - 0.2 * logp_next
    )
    xa = np.concatenate([np.asarray(batch["obs"]), np.asarray(batch["action"])], 1)
    q = [relu_mlp(c, xa) for c in net["critics"]]
    expected = 0.5 * sum(np.mean((qi - target) ** 2) for qi in q)
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(q1), q[0], rtol=1e-5, atol=1e-6)


def test_config_rejects_bad_values():
    for kw, name in [
        (dict(buffer_size=100, num_envs=64), "buffer_size"),
        (dict(learning_starts=10**7), "learning_starts"),
        (dict(tau=0.0), "tau"),
        (dict(critic_warmup_updates=-1), "critic_warmup_updates"),
        (dict(interface="autopilot"), "interface"),
        (dict(qf_hidden=()), "qf_hidden"),
    ]:
        with pytest.raises(ValueError, match=name):
            dataclasses.replace(sac_jax.SACConfig(), **kw).check()


# --- Training state ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def params():
    return core.make_params(tracks.get("seed_sector"), start="anywhere", randomize_start=True)


def test_fresh_actor_is_the_qss_driver_with_its_noise(params):
    cfg = sac_jax.SACConfig(log_std_init=(-2.0, -2.0, -3.0))
    net = sac_jax.init_networks(jax.random.PRNGKey(0), cfg)
    obs, _ = jax.vmap(core.reset, (0, None))(jax.random.split(jax.random.PRNGKey(1), 64), params)
    mean, log_std = sac_jax.actor_dist(net["actor"], obs)
    assert np.abs(np.asarray(mean)).max() < 0.05  # a zero command: the QSS driver
    np.testing.assert_allclose(np.asarray(log_std).mean(0), [-2.0, -2.0, -3.0], atol=0.05)


@pytest.mark.slow
def test_exported_sb3_sac_acts_and_values_exactly_as_the_jax_networks(tmp_path):
    import torch
    from stable_baselines3 import SAC

    from f1_env.envs.gym_env import F1LapEnv

    cfg = dataclasses.replace(TINY, pi_hidden=(32, 32), qf_hidden=(24, 24))
    net = perturbed(sac_jax.init_networks(jax.random.PRNGKey(5), cfg))
    rng = np.random.default_rng(1)
    raw = rng.normal(0.3, 2.0, (1000, core.OBS_SIZE)).astype(np.float32)
    from agents.jaxrl.networks import obs_scale, obs_stats_init, obs_stats_update

    stats = obs_stats_update(obs_stats_init(), jnp.asarray(raw[:500]))
    env = F1LapEnv("seed_sector")
    path = tmp_path / "sac.zip"
    sac_jax.to_sb3(net, stats, cfg, env).save(path)
    model = SAC.load(path, device="cpu")
    sb3_actions, _ = model.predict(raw, deterministic=True)
    policy = sac_jax.acting_policy(net, stats)
    jax_actions = jax.vmap(lambda o: sac_jax.policy_apply(policy, o))(jnp.asarray(raw))
    np.testing.assert_allclose(sb3_actions, np.asarray(jax_actions), atol=2e-5)
    assert np.abs(np.asarray(jax_actions)).max() > 0.5  # the test sees real actions
    actions = rng.uniform(-1, 1, (50, 3)).astype(np.float32)
    offset, scale = obs_scale(stats)
    x = (jnp.asarray(raw[:50]) - offset) / scale
    for critic, key in ((model.critic, "critics"), (model.critic_target, "targets")):
        with torch.no_grad():
            q_sb3 = [q.numpy()[:, 0] for q in critic(torch.as_tensor(raw[:50]),
                                                      torch.as_tensor(actions))]  # fmt: skip
        q_jax = sac_jax.q_values(net[key], x, jnp.asarray(actions))
        for a, b in zip(q_sb3, q_jax):
            np.testing.assert_allclose(a, np.asarray(b), rtol=1e-4, atol=1e-4)
    assert float(model.log_ent_coef.detach()[0]) == pytest.approx(float(net["log_alpha"]))
    env.close()


# --- train.py end to end ----------------------------------------------------------------


# train.py end to end: the runs of this file and the buffer test below share one config (so
# one set of compiled programs): the shipped sac_seed_sector.yaml with a tiny buffer,
# networks and budget, a constant actor learning rate (the programs then do not depend on the
# budget, and the resumed run reuses them). A chunk is 8 iterations of 16 envs: 128
# transitions, 2560 env steps (a decision is 20 env steps); the first chunk only collects,
# the second trains the critics with the actor held, the third trains everything.
TINY_SAC = """\
sac:
  F1Lap-v0:
    base: sac_seed_sector.yaml
    gradient_steps: 2
    batch_size: 64
    buffer_size: 256
    learning_starts: 128
    pi_hidden: [16, 16]
    qf_hidden: [16, 16]
    anneal_actor_lr: false
    critic_warmup_updates: 16
    updates_per_call: 8
"""
N_ENVS = 16
CHUNK = N_ENVS * 8 * 20


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sacrun")
    config = folder / "sac_tiny.yaml"
    config.write_text(TINY_SAC)
    out = folder / "sac"
    train("--algo", "sac", "--backend", "jax", "--config", config, "--seeds", 0, 1,
          "--n-envs", N_ENVS, "--timesteps", 3 * CHUNK, "--eval-freq", 1, "--eval-episodes", 2,
          "--checkpoint-freq", 10**6, "--out", out, "--verbose", 0)  # fmt: skip
    return out, config


@pytest.mark.slow
def test_buffer_wraps_and_critic_warmup_holds_the_actor(sac_run):
    """The run's config, seeds and envs, chunk by chunk."""
    from agents.jaxrl import run as jax_run

    cfg, env_kwargs, _ = jax_run.load_config(sac_run[1], "sac")
    cfg = dataclasses.replace(cfg, num_envs=N_ENVS)
    assert (cfg.buffer_size, cfg.learning_starts, cfg.critic_warmup_updates) == (256, 128, 16)
    params = jax_run.make_train_params(env_kwargs, tracks.get("seed_sector"), N_ENVS)
    states = sac_jax.make_init(cfg, params)(jax.vmap(jax.random.PRNGKey)(jnp.arange(2)))
    leaves = lambda tree: [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]
    same = lambda a, b: all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b)))
    actor0, critics0 = leaves(states.net["actor"]), leaves(states.net["critics"])
    alpha0 = np.asarray(states.net["log_alpha"])
    chunk = sac_jax.make_train_chunk(cfg, params, 24, 2)
    states, m = chunk(states)  # iterations 0-7, 128 transitions: collect only
    assert (states.buffer.filled == 128).all() and (states.buffer.pos == 128).all()
    assert np.isnan(m["critic_loss"]).all()
    assert same(states.net["critics"], critics0)
    states, m = chunk(states)  # iterations 8-15: the critics train, the actor is held
    assert (states.buffer.filled == 256).all() and (states.buffer.pos == 0).all()  # wrapped
    assert np.isfinite(m["critic_loss"]).all()
    assert not same(states.net["critics"], critics0)
    assert same(states.net["actor"], actor0)
    assert np.array_equal(np.asarray(states.net["log_alpha"]), alpha0)
    states, m = chunk(states)  # iterations 16-23: released
    assert (states.buffer.filled == 256).all() and (states.buffer.pos == 128).all()
    assert not same(states.net["actor"], actor0)
    assert not np.array_equal(np.asarray(states.net["log_alpha"]), alpha0)
    # The buffer's last writes are the transitions the envs just made: next_obs is the
    # observation each env reached (before any reset), from an observation it was in.
    assert np.isfinite(np.asarray(states.buffer.next_obs)).all()


@pytest.mark.slow
def test_sac_run_writes_sb3_sac_models_that_drive_the_qss_driver(sac_run):
    from stable_baselines3 import SAC

    from agents.drivers import load_driver

    out, _ = sac_run
    for seed in (0, 1):
        rec = json.loads((out / f"seed_{seed}" / "run.json").read_text())
        assert rec["backend"] == "jax" and rec["algo"] == "sac" and rec["status"] == "finished"
        assert rec["timesteps"] == 3 * CHUNK and len(rec["evaluations"]) == 3
        assert (out / f"seed_{seed}" / "learning_curve.png").stat().st_size > 0
        SAC.load(out / f"seed_{seed}" / "final_model.zip", device="cpu")
    driver = load_driver(str(out / "seed_0" / "best_model.zip"), tracks.get("seed_sector"))
    assert driver.env_id == "F1LapCommands-v0" and type(driver.model).__name__ == "SAC"
    assert (out / "checkpoint.npz").stat().st_size > 0


@pytest.mark.slow
def test_sac_run_resumes_and_rejects_the_other_algorithms_checkpoint(sac_run, tmp_path):
    from agents import cli

    out, config = sac_run
    resumed = tmp_path / "resumed"
    common = ["--backend", "jax", "--config", config, "--seeds", 0, 1, "--n-envs", N_ENVS,
              "--eval-freq", 1, "--eval-episodes", 2, "--verbose", 0]  # fmt: skip
    train("--algo", "sac", *common, "--timesteps", 4 * CHUNK, "--resume",
          out / "checkpoint.npz", "--out", resumed)  # fmt: skip
    rec = json.loads((resumed / "seed_0" / "run.json").read_text())
    assert rec["timesteps"] == 4 * CHUNK and len(rec["evaluations"]) == 4
    bad = tmp_path / "bad"
    with pytest.raises(cli.UsageError) as refused:
        cli.main(["--algo", "ppo", "--backend", "jax", "--seeds", "0", "1", "--timesteps", "1000",
                  "--resume", str(out / "checkpoint.npz"), "--out", str(bad)])  # fmt: skip
    assert "checkpoint of a jax sac run" in str(refused.value)
    assert "\n" not in str(refused.value) and not bad.exists()
