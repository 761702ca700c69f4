"""The JAX PPO backend: loss pieces on hand-computed batches, the SB3 export, the training
episode options of the core, sharding over devices, and ``train.py --backend jax`` end to end
on a tiny budget with its bad input."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.jaxrl import networks, wrappers
from agents.jaxrl import ppo as ppo_jax
from f1_env.envs import core, rollout
from f1_env.track import builtin as tracks

ROOT = Path(__file__).resolve().parents[1]


def run_script(name, *args, timeout=600, env_extra=None):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), **(env_extra or {}))
    return subprocess.run(
        [sys.executable, str(ROOT / name), *map(str, args)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# --- Loss pieces ------------------------------------------------------------------------


def test_gae_on_a_hand_computed_rollout():
    # One env, three steps: step 0 ordinary, step 1 truncated (bootstrap with V(s') = 2.0,
    # then a new episode), step 2 terminal (no bootstrap).
    g, lam = 0.9, 0.5
    rewards = jnp.array([[1.0], [0.5], [-2.0]])
    values = jnp.array([[0.4], [0.3], [0.2]])
    next_values = jnp.array([[0.3], [2.0], [7.0]])
    terminals = jnp.array([[0.0], [0.0], [1.0]])
    dones = jnp.array([[0.0], [1.0], [1.0]])
    adv, target = ppo_jax.gae(rewards, values, next_values, terminals, dones, g, lam)
    d2 = -2.0 - 0.2  # terminal: no bootstrap
    d1 = 0.5 + 0.9 * 2.0 - 0.3  # truncated: bootstrap, recursion cut
    d0 = 1.0 + 0.9 * 0.3 - 0.4
    expected = np.array([d0 + g * lam * d1, d1, d2])
    np.testing.assert_allclose(np.asarray(adv)[:, 0], expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(target)[:, 0], expected + [0.4, 0.3, 0.2], rtol=1e-6)


def test_clipped_objective_on_a_hand_computed_batch():
    cfg = ppo_jax.PPOConfig(pi_hidden=(4,), vf_hidden=(4,), clip_eps=0.2, vf_coef=0.0, ent_coef=0.0)
    net = networks.init_network(jax.random.PRNGKey(0), cfg)
    obs = jax.random.normal(jax.random.PRNGKey(1), (4, core.OBS_SIZE))
    mean = networks.mlp_apply(net["pi"], obs, "tanh")
    action = mean + 0.1
    logp_now = networks.gaussian_log_prob(mean, net["log_std"], action)
    # Old log-probs chosen so that the ratios are 1.5, 0.5, 1.1, 0.9.
    ratios = np.array([1.5, 0.5, 1.1, 0.9])
    logp_old = logp_now - jnp.log(ratios)
    adv = jnp.array([1.0, 1.0, -1.0, -1.0])
    batch = dict(obs=obs, action=action, logp=logp_old, adv=adv, target=jnp.zeros(4))
    _, aux = ppo_jax.ppo_loss(net, batch, cfg)
    a = (np.asarray(adv) - 0.0) / (np.std(np.asarray(adv)) + 1e-8)  # mean 0, std 1
    clipped = np.clip(ratios, 0.8, 1.2)
    expected = -np.mean(np.minimum(ratios * a, clipped * a))
    # By hand: min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; -min(-1.1, -1.1) ; -min(-0.9, -0.9)
    assert expected == pytest.approx(-(1.2 + 0.5 - 1.1 - 0.9) / 4, rel=1e-6)
    assert float(aux["pg_loss"]) == pytest.approx(expected, rel=1e-5)
    assert float(aux["clip_frac"]) == pytest.approx(0.5)


def test_gaussian_log_prob_matches_scipy():
    from scipy.stats import norm

    mean = np.array([0.1, -0.3, 0.7])
    log_std = np.array([-1.0, -0.5, 0.2])
    x = np.array([0.0, 0.2, 0.5])
    expected = norm.logpdf(x, mean, np.exp(log_std)).sum()
    assert float(networks.gaussian_log_prob(mean, log_std, x)) == pytest.approx(expected, rel=1e-6)
    entropy = norm.entropy(mean, np.exp(log_std)).sum()
    assert float(networks.gaussian_entropy(jnp.asarray(log_std))) == pytest.approx(
        entropy, rel=1e-6
    )


def test_running_observation_statistics_match_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(2.0, 3.0, (500, 5)), rng.normal(-1.0, 0.5, (300, 5))
    stats = networks.obs_stats_init(5)
    stats = networks.obs_stats_update(networks.obs_stats_update(stats, a), b)
    both = np.concatenate([a, b])
    np.testing.assert_allclose(stats.mean, both.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stats.var, both.var(0), rtol=1e-3)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="num_minibatches"):
        ppo_jax.PPOConfig(num_envs=6, num_steps=1, num_minibatches=4).check()
    with pytest.raises(ValueError, match="gamma"):
        ppo_jax.PPOConfig(gamma=1.5).check()
    with pytest.raises(ValueError, match="activation"):
        ppo_jax.PPOConfig(activation="sigmoid").check()


# --- Export -----------------------------------------------------------------------------


@pytest.mark.slow
def test_exported_sb3_policy_acts_exactly_as_the_jax_policy():
    from f1_env.envs.gym_env import F1LapEnv

    cfg = ppo_jax.PPOConfig(pi_hidden=(32, 32), vf_hidden=(16, 16))
    net = networks.init_network(jax.random.PRNGKey(3), cfg)
    # Non-trivial weights and normalisation, so that the folding is exercised.
    net = jax.tree_util.tree_map(
        lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(x.size), x.shape), net
    )
    rng = np.random.default_rng(0)
    raw = rng.normal(0.3, 2.0, (1000, core.OBS_SIZE)).astype(np.float32)
    stats = networks.obs_stats_update(networks.obs_stats_init(), jnp.asarray(raw[:500]))
    env = F1LapEnv("seed_sector")
    model = ppo_jax.to_sb3(net, stats, cfg, env)
    sb3_actions, _ = model.predict(raw, deterministic=True)
    jax_actions = jax.vmap(lambda o: networks.policy_apply(networks.acting_policy(net, stats), o))(
        jnp.asarray(raw)
    )
    np.testing.assert_allclose(sb3_actions, np.asarray(jax_actions), atol=2e-5)
    assert np.abs(np.asarray(jax_actions)).max() > 0.5  # the test sees real actions
    import torch

    with torch.no_grad():
        v = model.policy.predict_values(torch.as_tensor(raw[:50])).numpy()[:, 0]
    offset, scale = networks.obs_scale(stats)
    v_jax = networks.mlp_apply(net["vf"], (jnp.asarray(raw[:50]) - offset) / scale, "tanh")
    np.testing.assert_allclose(v, np.asarray(v_jax)[:, 0], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), net["log_std"], rtol=1e-6)
    env.close()


@pytest.mark.slow
def test_from_sb3_inverts_the_export():
    """A policy exported to SB3 and read back acts as before, on raw observations."""
    from f1_env.envs.gym_env import F1LapEnv

    cfg = ppo_jax.PPOConfig(pi_hidden=(32, 16), vf_hidden=(8,))
    net = networks.init_network(jax.random.PRNGKey(5), cfg)
    net = jax.tree_util.tree_map(
        lambda x: x + 0.3 * jax.random.normal(jax.random.PRNGKey(x.size + 1), x.shape), net
    )
    rng = np.random.default_rng(1)
    raw = jnp.asarray(rng.normal(0.2, 1.5, (1000, core.OBS_SIZE)).astype(np.float32))
    stats = networks.obs_stats_update(networks.obs_stats_init(), raw[:300])
    env = F1LapEnv("seed_sector")
    back, back_stats, layout = ppo_jax.from_sb3(ppo_jax.to_sb3(net, stats, cfg, env))
    env.close()
    assert layout == dict(pi_hidden=(32, 16), vf_hidden=(8,), activation="tanh")
    act = jax.vmap(lambda o, p: networks.policy_apply(p, o), (0, None))
    before = act(raw, networks.acting_policy(net, stats))
    after = act(raw, networks.acting_policy(back, back_stats))
    np.testing.assert_allclose(np.asarray(after), np.asarray(before), atol=2e-5)
    np.testing.assert_allclose(np.asarray(back["log_std"]), np.asarray(net["log_std"]), rtol=1e-6)
    with pytest.raises(ValueError, match="not an SB3 PPO"):
        ppo_jax.from_sb3(object())


@pytest.mark.slow
def test_repeated_action_equals_that_many_steps_and_freezes_at_the_end():
    params = core.make_params(tracks.get("seed_sector"), start="anywhere", randomize_start=True)
    obs, state = jax.vmap(core.reset, (0, None))(jax.random.split(jax.random.PRNGKey(2), 4), params)
    # Envs 0-1 hold a little throttle, envs 2-3 steer hard left: some leave the road on the way.
    action = jnp.asarray([[0.0, 0.2, -1.0]] * 2 + [[1.0, 1.0, -1.0]] * 2)
    k = 40
    cfg = ppo_jax.PPOConfig(action_repeat=k)
    o2, s2, r, term, trunc, info = wrappers.repeated_step(cfg, params, state, obs, action)
    step = jax.jit(jax.vmap(core.step, (None, 0, 0, None)))
    o, st, total = obs, state, np.zeros(4)
    ended, terminated, reasons = np.zeros(4, bool), np.zeros(4, bool), np.zeros(4, int)
    for _ in range(k):
        on = ~ended
        o_n, st_n, r_n, te, tr, inf = step(None, st, action, params)
        total += np.where(on, np.asarray(r_n), 0.0)
        pick = lambda a, b: jnp.where(on.reshape((4,) + (1,) * (a.ndim - 1)), a, b)
        st = jax.tree_util.tree_map(pick, st_n, st)
        o = pick(o_n, o)
        ends_now = on & np.asarray(te | tr)
        terminated |= on & np.asarray(te)
        reasons = np.where(ends_now, np.asarray(inf["reason"]), reasons)
        ended |= ends_now
    np.testing.assert_allclose(np.asarray(r), total, rtol=1e-4, atol=1e-6)  # float32 sums
    # float32 over 40 steps (160 substeps) of two programs fused differently; one step more
    # or less would move the observations by > 1e-3
    np.testing.assert_allclose(np.asarray(o2), np.asarray(o), rtol=1e-5, atol=1e-5)
    assert terminated.any() and not terminated.all()  # both cases are exercised
    assert np.asarray(term).tolist() == terminated.tolist()
    got = np.asarray(info["reason"])
    assert got[terminated].tolist() == reasons[terminated].tolist()
    assert all(core.REASONS[x] in ("off_track", "spun") for x in got[terminated])
    assert not np.asarray(trunc).any()


# --- Training episodes in the core ------------------------------------------------------


@pytest.mark.slow
def test_start_anywhere_spreads_starts_at_the_reference_speed():
    track = tracks.get("seed_sector")
    params = core.make_params(track, start="anywhere")
    keys = jax.random.split(jax.random.PRNGKey(0), 256)
    _, states = jax.vmap(core.reset, (0, None))(keys, params)
    s = np.asarray(states.vehicle.s_m)
    assert s.min() >= 0 and s.max() < float(track.length_m)
    # Uniform over the track: every tenth of it holds some starts.
    hist, _ = np.histogram(s, bins=10, range=(0, float(track.length_m)))
    assert hist.min() > 5
    ref = np.interp(
        s,
        np.arange(len(params.ref_speed_mps)) * float(track.ds_m),
        np.asarray(params.ref_speed_mps),
    )
    np.testing.assert_allclose(np.asarray(states.vehicle.vx_mps), ref, rtol=1e-4)
    # The time limit is the lap factor x the reference time still to go.
    to_go = float(params.ref_lap_time_s) - np.asarray(core.ref_time(params, jnp.asarray(s)))
    np.testing.assert_allclose(np.asarray(states.time_limit_s), 2.0 * to_go, rtol=1e-4)
    # The standard start is unchanged by the option's existence.
    _, line = core.reset(jax.random.PRNGKey(0), core.make_params(track))
    assert float(line.vehicle.s_m) == 0.0


def steer_left(_, obs):
    return jnp.array([1.0, 1.0, -1.0])


@pytest.mark.parametrize("forfeit", ["to_go", "gain", "none"])
@pytest.mark.slow
def test_crash_forfeit_modes(forfeit):
    track = tracks.get("seed_sector")
    params = core.make_params(track, crash_forfeit=forfeit, crash_penalty_s=5.0)
    _, final, recs = rollout.rollout(steer_left, None, jax.random.PRNGKey(0), params, 400)
    assert core.REASONS[int(final.reason)] in ("off_track", "spun")
    last = int(np.asarray(recs["valid"]).sum()) - 1
    crash = float(recs["info"]["reward_crash"][last])
    s_end, t_end = float(recs["info"]["s_m"][last]), float(recs["info"]["time_s"][last])
    ref_at = lambda s: float(core.ref_time(params, jnp.asarray(s)))
    to_go = float(params.ref_lap_time_s) - ref_at(s_end)
    gain = ref_at(s_end) - ref_at(0.0) - t_end
    expected = {"to_go": -(to_go + 5.0), "gain": -(max(gain, 0.0) + 5.0), "none": -5.0}
    assert crash == pytest.approx(expected[forfeit], rel=1e-5)


@pytest.mark.slow
def test_gain_forfeit_takes_back_the_time_gained_before_a_crash():
    """The QSS driver's steering with full throttle and no braking: the car is ahead of the
    reference when it runs off at the first braking zone; the crash costs exactly that lead
    plus the penalty, so the episode's return is -penalty."""
    from f1_env.envs.qss_driver import QSSDriver

    track = tracks.get("seed_sector")
    qss_driver = QSSDriver(track)
    flat_out = lambda _, obs: qss_driver.jax_policy(obs).at[1].set(1.0).at[2].set(-1.0)
    params = core.make_params(track, crash_forfeit="gain", crash_penalty_s=5.0)
    _, final, recs = rollout.rollout(flat_out, None, jax.random.PRNGKey(0), params, 2000)
    assert core.REASONS[int(final.reason)] in ("off_track", "spun")
    rewards = np.asarray(recs["reward"])[np.asarray(recs["valid"])]
    gained = rewards[:-1].sum()
    assert gained > 0.1  # ahead of the reference before the crash
    assert rewards.sum() == pytest.approx(-5.0, abs=1e-3)


def test_make_params_rejects_bad_training_options():
    track = tracks.get("seed_sector")
    with pytest.raises(ValueError, match="start"):
        core.make_params(track, start="random")
    for bad in ("no", True, None):
        with pytest.raises(ValueError, match="crash_forfeit"):
            core.make_params(track, crash_forfeit=bad)
    for bad in (-3.5, float("nan"), "1"):
        with pytest.raises(ValueError, match="off_track_margin_m"):
            core.make_params(track, off_track_margin_m=bad)


def drift_left(_, obs):
    return jnp.array([0.08, 0.2, -1.0])


@pytest.mark.parametrize("margin", [1.0, -1.0])
@pytest.mark.slow
def test_off_track_margin_sets_where_the_road_ends(margin):
    """Drifting off the left edge ends the episode when the centre is ``margin`` beyond the
    edge (negative: inside it), not before."""
    track = tracks.get("seed_sector")
    params = core.make_params(track, off_track_margin_m=margin)
    _, final, recs = rollout.rollout(drift_left, None, jax.random.PRNGKey(0), params, 600)
    assert core.REASONS[int(final.reason)] == "off_track"
    valid = np.asarray(recs["valid"])
    n = np.asarray(recs["state"].vehicle.n_m)[valid]
    s = np.asarray(recs["state"].vehicle.s_m)[valid]
    left = np.interp(s, np.asarray(track.s_m), np.asarray(track.half_width_left_m))
    assert n[-1] > left[-1] + margin
    assert np.all(n[:-1] <= left[:-1] + margin)


# --- Training ---------------------------------------------------------------------------


# The training test's config and envs, also the sharded test's (its initial states are then
# that program's, from the persistent compilation cache).
TRAINING = ppo_jax.PPOConfig(num_envs=64, num_steps=32, num_minibatches=4, updates_per_call=15)
TRAINING_ENVS = dict(start="anywhere", crash_forfeit="gain", randomize_start=True)


@pytest.mark.slow
def test_training_improves_the_return_on_a_tiny_budget():
    """A few PPO iterations must raise the batch reward of the fresh policy (it learns
    something) and every metric stays finite."""
    params = core.make_params(tracks.get("seed_sector"), **TRAINING_ENVS)
    init = ppo_jax.make_init(TRAINING, params, 45)
    chunk = ppo_jax.make_train_chunk(TRAINING, params, 45, 1)
    state = init(jax.vmap(jax.random.PRNGKey)(jnp.arange(1)))
    rewards = []
    for _ in range(3):
        state, m = chunk(state)
        assert all(np.isfinite(np.asarray(v)).all() for v in m.values())
        rewards.append(float(np.mean(m["reward"])))
    assert rewards[-1] > rewards[0], rewards


@pytest.mark.slow
def test_sharded_training_over_two_devices_runs(tmp_path):
    """One update of two seeds, the env batch split over two (host) devices."""
    code = (
        "import jax, jax.numpy as jnp, numpy as np\n"
        "from f1_env.util import jax_cache\n"
        "jax_cache.enable()\n"
        "from agents.jaxrl import ppo as ppo_jax\n"
        "from f1_env.envs import core\n"
        "from f1_env.track import builtin as tracks\n"
        "assert jax.device_count() == 2\n"
        f"cfg = ppo_jax.PPOConfig(num_envs={TRAINING.num_envs}, num_steps={TRAINING.num_steps},"
        f" num_minibatches={TRAINING.num_minibatches}, updates_per_call=1)\n"
        f"p = core.make_params(tracks.get('seed_sector'), **{TRAINING_ENVS!r})\n"
        "st = ppo_jax.make_init(cfg, p, 45)(jax.vmap(jax.random.PRNGKey)(jnp.arange(2)))\n"
        "st = ppo_jax.shard_envs(st)\n"
        "assert len(st.obs.sharding.device_set) == 2\n"
        "st, m = ppo_jax.make_train_chunk(cfg, p, 45, 2)(st)\n"
        "assert len(st.obs.sharding.device_set) == 2\n"
        "assert np.isfinite(np.asarray(m['reward'])).all()\n"
        "print('ok')\n"
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-3000:]


# train.py end to end: every run of this file trains the command policy of the shipped
# ppo_seed_sector.yaml on a tiny budget and network, with the settings that let one compiled
# set of programs serve the first run, its resumption and the run that goes on from its best
# models (the learning rate constant, so the programs do not depend on the budget; raw
# observations, as --init requires). Each decision is 10 env steps.
TINY_PPO = """\
ppo:
  F1Lap-v0:
    base: ppo_seed_sector.yaml
    num_steps: 8
    num_epochs: 1
    num_minibatches: 2
    pi_hidden: [16]
    vf_hidden: [16]
    anneal_lr: false
    normalize_obs: false
    vf_warmup_updates: 2
    updates_per_call: 2
"""
N_ENVS = 16
UPDATE = N_ENVS * 8 * 10  # env steps per update
CHUNK = 2 * UPDATE  # env steps per host call (updates_per_call 2): one evaluation each


def train(*args):
    """``train.py ARGS`` in this process: the runs of a file share its compiled programs."""
    from agents import cli

    assert cli.main([str(a) for a in args]) == 0


@pytest.fixture(scope="module")
def tiny_ppo(tmp_path_factory):
    path = tmp_path_factory.mktemp("config") / "ppo_tiny.yaml"
    path.write_text(TINY_PPO)
    return path


@pytest.fixture(scope="module")
def jax_run(tmp_path_factory, tiny_ppo):
    out = tmp_path_factory.mktemp("jaxrun") / "ppo"
    train("--algo", "ppo", "--backend", "jax", "--config", tiny_ppo, "--seeds", 0, 1,
          "--n-envs", N_ENVS, "--timesteps", 2 * CHUNK, "--eval-freq", 1, "--eval-episodes", 2,
          "--checkpoint-freq", 10 * CHUNK, "--out", out, "--verbose", 0)  # fmt: skip
    return out


@pytest.mark.slow
def test_value_warmup_holds_the_policy_then_releases_it(tiny_ppo):
    """The run's own config, seeds and envs (the programs the runs below compile): the first
    chunk (updates 0 and 1) trains the critic only, the second everything."""
    from agents.jaxrl import run as jax_run

    cfg, env_kwargs, _ = jax_run.load_config(tiny_ppo)
    cfg = dataclasses.replace(cfg, num_envs=N_ENVS)
    assert cfg.vf_warmup_updates == cfg.updates_per_call == 2
    params = jax_run.make_train_params(env_kwargs, tracks.get("seed_sector"), N_ENVS)
    state = ppo_jax.make_init(cfg, params, 4)(jax.vmap(jax.random.PRNGKey)(jnp.arange(2)))
    chunk = ppo_jax.make_train_chunk(cfg, params, 4, 2)
    pi0, vf0, std0 = (
        jax.tree_util.tree_map(np.asarray, state.net[k]) for k in ("pi", "vf", "log_std")
    )
    state, _ = chunk(state)  # updates 0 and 1: the critic only
    same = lambda a, b: all(
        np.array_equal(x, y)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b))
    )
    assert same(state.net["pi"], pi0) and same(state.net["log_std"], std0)
    assert not same(state.net["vf"], vf0)
    state, _ = chunk(state)  # updates 2 and 3: everything
    assert not same(state.net["pi"], pi0)


@pytest.mark.slow
def test_jax_run_writes_models_records_and_curves(jax_run):
    for seed in (0, 1):
        folder = jax_run / f"seed_{seed}"
        for name in (
            "final_model.zip",
            "best_model.zip",
            "run.json",
            "curve.csv",
            "learning_curve.png",
        ):
            assert (folder / name).stat().st_size > 0, (seed, name)
        rec = json.loads((folder / "run.json").read_text())
        assert rec["backend"] == "jax" and rec["seed"] == seed and rec["status"] == "finished"
        assert len(rec["evaluations"]) == 2 and rec["evaluations"][-1]["episodes"] == 2
        assert rec["timesteps"] == 2 * CHUNK
        assert rec["hyperparams"]["num_envs"] == N_ENVS  # --n-envs over the config's 512
    assert (jax_run / "checkpoint.npz").stat().st_size > 0
    assert any((jax_run / "tb").rglob("events.out.tfevents.*"))
    summary = json.loads((jax_run / "run.json").read_text())
    assert [r["seed"] for r in summary["results"]] == [0, 1]
    assert not list(jax_run.rglob(".*tmp*"))


@pytest.mark.slow
def test_jax_model_loads_with_plain_sb3_and_in_evaluate(jax_run, tmp_path):
    from stable_baselines3 import PPO

    from agents import evaluation

    model = PPO.load(jax_run / "seed_0" / "final_model.zip", device="cpu")
    assert model.observation_space.shape == (core.OBS_SIZE,)
    out = tmp_path / "eval"
    status = evaluation.main(
        ["--policy", str(jax_run / "seed_0" / "final_model.zip"), "--track", "seed_sector",
         "--episodes", "1", "--no-video", "--no-optimal", "--out", str(out)]
    )  # fmt: skip
    assert status == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["drivers"]["final_model"]["episodes"] == 1


@pytest.mark.slow
def test_jax_resume_continues_the_run(jax_run, tmp_path):
    out = tmp_path / "resumed"
    train("--algo", "ppo", "--backend", "jax", "--seeds", 0, 1, "--n-envs", N_ENVS,
          "--timesteps", 3 * CHUNK, "--eval-freq", 1, "--eval-episodes", 2, "--out", out,
          "--resume", jax_run / "checkpoint.npz", "--verbose", 0)  # fmt: skip
    rec = json.loads((out / "seed_1" / "run.json").read_text())
    assert rec["timesteps"] == 3 * CHUNK and len(rec["evaluations"]) == 3
    first = json.loads((jax_run / "seed_1" / "run.json").read_text())["evaluations"]
    assert rec["evaluations"][:2] == first  # the checkpoint's evaluations go on


BAD_INPUT = [
    (["--backend", "tpu"], "invalid choice: 'tpu'"),
    (["--backend", "jax", "--seeds", "0", "one"], "invalid int value: 'one'"),
    (["--backend", "jax", "--seeds", "1", "1"], "repeated seed"),
    (["--backend", "jax", "--algo", "sac", "--init", "RUN"], "--init is for --algo ppo"),
    (["--backend", "jax", "--warm-start", "qss"], "--warm-start is for --backend sb3"),
    (["--backend", "sb3", "--seeds", "0", "1"], "--seeds is for --backend jax"),
    (["--backend", "jax", "--resume", "RUN/final_model.zip"], "SB3 checkpoint"),
    (["--backend", "sb3", "--resume", "RUN/checkpoint.npz"], "jax-backend checkpoint"),
    (["--backend", "jax", "--resume", "BAD/checkpoint.npz"], "not a jax-backend checkpoint"),
    (["--backend", "sb3", "--init", "RUN/final_model.zip"], "--init is for --backend jax"),
    (["--backend", "jax", "--init", "BAD/missing.zip"], "no such file or folder"),
    (["--backend", "jax", "--init", "BAD/checkpoint.npz"], "not an SB3 PPO model"),
    (["--backend", "jax", "--init", "BAD"], "no SB3 PPO model at"),
]


def bad_args(args, jax_run, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "checkpoint.npz").write_text("not a checkpoint")
    args = [
        a.replace("RUN", str(jax_run / "seed_0") if a.endswith(".zip") else str(jax_run)).replace(
            "BAD", str(bad)
        )
        for a in args
    ]
    if "--algo" not in args:
        args = ["--algo", "ppo", *args]
    return [*args, "--timesteps", "1000", "--out", str(tmp_path / "out")]


@pytest.mark.parametrize("args, message", BAD_INPUT)
@pytest.mark.slow
def test_jax_backend_bad_input_is_refused_in_one_line(jax_run, tmp_path, args, message):
    from agents import cli

    with pytest.raises(cli.UsageError) as refused:
        cli.main(bad_args(args, jax_run, tmp_path))
    assert message in str(refused.value) and "\n" not in str(refused.value)
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_jax_backend_bad_input_exits_2_with_one_line(jax_run, tmp_path):
    """The command line's side of the refusals above: exit status 2, the one line on stderr."""
    args, message = BAD_INPUT[8]
    proc = run_script("train.py", *bad_args(args, jax_run, tmp_path), timeout=300)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_jax_run_goes_on_from_each_seeds_best_model(jax_run, tiny_ppo, tmp_path):
    """--init with a run folder starts each seed from its own best model: the first
    evaluation, during the critic's warm-up, is that model's."""
    out = tmp_path / "ft"
    train("--algo", "ppo", "--backend", "jax", "--seeds", 0, 1, "--init", jax_run, "--config",
          tiny_ppo, "--n-envs", N_ENVS, "--timesteps", CHUNK, "--eval-freq", 1,
          "--eval-episodes", 2, "--out", out, "--verbose", 0)  # fmt: skip
    for seed in (0, 1):
        rec = json.loads((out / f"seed_{seed}" / "run.json").read_text())
        assert rec["initial_policy"][seed].endswith(f"seed_{seed}/best_model.zip")
        first = json.loads((jax_run / f"seed_{seed}" / "run.json").read_text())["best_evaluation"]
        ev = rec["evaluations"][0]
        assert ev["completion_rate"] == first["completion_rate"]
        assert ev["mean_progress"] == pytest.approx(first["mean_progress"], abs=1e-4)


def test_lateral_shaping_is_the_potential_difference():
    cfg = ppo_jax.PPOConfig(lateral_shaping_s=2.0, gamma=0.9)
    i = core.OBS_NAMES.index("n")
    obs = jnp.zeros((2, core.OBS_SIZE)).at[0, i].set(0.5).at[1, i].set(-0.25)  # n = 3, -1.5 m
    phi = wrappers.lateral_potential(obs, cfg)
    np.testing.assert_allclose(np.asarray(phi), [-2.0 * 0.25, -2.0 * 0.0625])
    path = jnp.zeros((6, core.OBS_SIZE)).at[:, i].set(0.4)
    assert float(wrappers.lateral_potential(path, ppo_jax.PPOConfig()).sum()) == 0.0


# --- Command policies of the QSS driver (interface: qss_commands) -------------------------


def test_zero_command_is_the_qss_driver_and_commands_move_its_targets():
    from f1_env.envs.qss_driver import COMMAND_LINE_M, QSSDriver, commanded_action

    track = tracks.get("seed_sector")
    params = core.make_params(track, start="anywhere", randomize_start=True)
    reset = jax.jit(jax.vmap(core.reset, (0, None)))
    obs, _ = reset(jax.random.split(jax.random.PRNGKey(4), 64), params)
    driver = QSSDriver(track)
    # One compiled program each, not an op-by-op vmap (a few hundred small compilations).
    policy = jax.jit(jax.vmap(driver.jax_policy))
    commanded = jax.jit(jax.vmap(lambda o, u: commanded_action(o, u, driver.params), (0, None)))
    plain = policy(obs)
    cmd = lambda u: commanded(obs, jnp.asarray(u, jnp.float32))
    # Two programs that XLA fuses differently: equal to float32 rounding (a few ulps).
    np.testing.assert_allclose(
        np.asarray(cmd([0.0, 0.0, 0.0])), np.asarray(plain), rtol=2e-6, atol=1e-8
    )
    # A target 1 m to the left is the plain driver seen from a car 1 m further right.
    i = core.OBS_NAMES.index("n")
    shifted = obs.at[:, i].add(-1.0 / 6.0)
    np.testing.assert_allclose(
        np.asarray(cmd([1.0 / COMMAND_LINE_M, 0.0, 0.0])), np.asarray(policy(shifted)), atol=1e-6
    )
    steer = np.asarray(cmd([0.0, 0.0, 1.0]))[:, 0] - np.asarray(plain)[:, 0]
    unclipped = np.abs(np.asarray(plain)[:, 0]) < 0.85
    np.testing.assert_allclose(steer[unclipped], 0.1, atol=1e-6)


@pytest.mark.slow
def test_command_policy_run_exports_a_driver_that_drives_the_qss_driver(jax_run):
    """The run above trains the command policy of ppo_seed_sector.yaml: its best model is a
    driver of F1LapCommands-v0, and plain SB3 on the env its zip records maps the command as
    the core does."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from agents.drivers import load_driver
    from f1_env.envs.qss_driver import commanded_action
    from f1_env.envs.wrappers import ActionInterface

    out = jax_run / "seed_0"
    rec = json.loads((out / "run.json").read_text())
    assert rec["hyperparams"]["interface"] == "qss_commands"
    assert rec["hyperparams"]["action_repeat"] == 10
    track = tracks.get("seed_sector")
    driver = load_driver(str(out / "best_model.zip"), track)
    assert driver.env_id == "F1LapCommands-v0" and driver.action_repeat == 10
    model = PPO.load(out / "best_model.zip", device="cpu")
    env = gym.make(model.f1lap_env["env_id"], **model.f1lap_env["env_kwargs"])
    while not isinstance(env, ActionInterface):
        env = env.env
    assert env.interface == "qss_commands" and env.action_repeat == 10
    params = core.make_params(track, start="anywhere", randomize_start=True)
    reset = jax.jit(jax.vmap(core.reset, (0, None)))
    obs, _ = reset(jax.random.split(jax.random.PRNGKey(5), 50), params)
    obs = np.asarray(obs)
    command, _ = model.predict(obs, deterministic=True)
    assert np.abs(command).max() > 1e-3  # trained commands, not the fresh policy's zero
    expected = jax.jit(jax.vmap(lambda o, u: commanded_action(o, u, params.vehicle)))(obs, command)
    mapped = np.stack([env.env_action(o, u) for o, u in zip(obs, command)])
    np.testing.assert_allclose(mapped, np.asarray(expected), atol=2e-5)  # torch vs XLA float32


def test_scaled_steer_scales_the_steering_with_speed_only():
    from f1_env.envs.interfaces import FULL_LOCK_SPEED_MPS, env_action

    i = core.OBS_NAMES.index("vx")
    action = jnp.asarray([0.8, 0.3, -0.6])
    for v, scale in ((10.0, 1.0), (FULL_LOCK_SPEED_MPS, 1.0), (50.0, 0.5), (100.0, 0.25)):
        obs = jnp.zeros(core.OBS_SIZE).at[i].set(v / core.SPEED_SCALE_MPS)
        out = np.asarray(env_action("scaled_steer", obs, action, None))
        np.testing.assert_allclose(out, [0.8 * scale, 0.3, -0.6], rtol=1e-6)
    with pytest.raises(ValueError, match="interface = 'mirror'"):
        env_action("mirror", jnp.zeros(core.OBS_SIZE), action, None)


def test_one_foot_applies_the_pedal_pressed_harder_and_releases_the_other():
    """Pedals in the env's [-1, 1] convention ((a + 1) / 2 is the pedal, -1 released); the
    steering is scaled_steer's."""
    from f1_env.envs.interfaces import env_action

    i = core.OBS_NAMES.index("vx")
    obs = jnp.zeros(core.OBS_SIZE).at[i].set(50.0 / core.SPEED_SCALE_MPS)
    cases = (
        ((1.0, -0.8), (1.0, -1.0)),  # full throttle, brake noise released
        ((0.2, 0.9), (-1.0, 0.9)),  # braking, throttle noise released
        ((-1.0, -1.0), (-1.0, -1.0)),  # coasting
        ((0.3, 0.3), (-1.0, -1.0)),  # a tie releases both
        ((3.0, -2.0), (1.0, -1.0)),  # clipped first
    )
    for (throttle, brake), expected in cases:
        out = np.asarray(env_action("one_foot", obs, jnp.asarray([0.8, throttle, brake]), None))
        np.testing.assert_allclose(out, [0.4, *expected], atol=1e-6)
