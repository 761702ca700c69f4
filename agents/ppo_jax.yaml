# Hyperparameters of train.py --backend jax (agents/ppo_jax.py), keyed by algorithm then env id.
#
# Run keys: n_timesteps (default budget [env steps] per seed) and env_kwargs (keywords of
# f1_env.core.make_params for the training envs; evaluation always uses the standard start with
# randomize_start). Every other key is a field of agents.ppo_jax.PPOConfig.
#
# Learning from a fresh policy needs episodes that start everywhere on the track at the
# reference speed there (start: anywhere), so that every corner is met from the first update,
# and a crash that costs a fixed 5 s (crash_forfeit: false) rather than the reference time
# still to go (up to ~50 s, which teaches a fresh policy to crawl). Training episodes are
# truncated after episode_steps and bootstrapped, so a time limit is never a free exit.

ppo:
  F1Lap-v0:
    n_timesteps: 100000000
    env_kwargs:
      start: anywhere
      crash_forfeit: false
      randomize_start: true
    num_envs: 1024
    num_steps: 32            # 32 768 samples per update
    num_epochs: 4
    num_minibatches: 8
    learning_rate: 3.0e-4
    anneal_lr: true
    gamma: 0.995             # 4 s horizon at 50 Hz: longer than the 2-3 s of a braking zone
    gae_lambda: 0.95
    clip_eps: 0.2
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    pi_hidden: [64, 64]
    vf_hidden: [64, 64]
    activation: tanh
    log_std_init: [-1.0, -1.0, -1.0]   # std 0.37: at std 1 random steering leaves the track
    initial_action: [0.0, 0.0, -1.0]   # brake released (pedal a -> (a + 1) / 2)
    reward_scale: 1.0
    episode_steps: 1000      # 20 s
    normalize_obs: true
    updates_per_call: 20
