# Hyperparameters of train.py --backend jax (agents/jaxrl/ppo.py), keyed by algorithm then env id.
#
# Run keys: n_timesteps (default budget [env steps] per seed) and env_kwargs (keywords of
# f1_env.envs.core.make_params for the training envs; evaluation always uses the standard start with
# randomize_start). Every other key is a field of agents.jaxrl.ppo.PPOConfig.
#
# Learning from a fresh policy needs episodes that start everywhere on the track at the
# reference speed there (start: anywhere), so that every corner is met from the first update,
# and a crash that costs 10 s plus the time gained on the reference in the episode so far
# (crash_forfeit: gain): bounded, unlike the reference time still to go (up to ~50 s, which
# teaches a fresh policy to crawl), and overspeeding into a braking zone gains nothing.
# Training episodes are truncated after episode_steps and bootstrapped, so a time limit is
# never a free exit.

ppo:
  F1Lap-v0:
    n_timesteps: 100000000
    env_kwargs:
      start: anywhere
      crash_forfeit: gain
      # 10 s rather than the env's default 5: at 5 s, 3 seeds settled into driving ~30 %
      # above the reference's mean speed and crashing in ~40 % of the 20 s episodes.
      crash_penalty_s: 10.0
      randomize_start: true
    # Steering scaled by min(1, 25 m/s / v) (agents.actions): the whole lock at hairpin
    # speeds, +-6 deg at 80 m/s. With the plain steering (std 0.08 of the lock everywhere) 3
    # seeds first lapped at 13, 34 and 44 M steps and plateaued 6-14 % off the QSS driver.
    interface: scaled_steer
    num_envs: 1024
    num_steps: 32            # 32 768 samples per update
    num_epochs: 4
    num_minibatches: 32      # 128 gradient steps per update
    learning_rate: 3.0e-4
    anneal_lr: true
    # 10 s horizon at 50 Hz: longer than a 2-3 s braking zone, and stopping is worth
    # -0.02 / (1 - gamma) = -10 s, as much as a crash: stalling never beats driving.
    gamma: 0.998
    gae_lambda: 0.95
    clip_eps: 0.2
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    pi_hidden: [64, 64]
    vf_hidden: [64, 64]
    activation: tanh
    # std 0.14 of the (scaled) steering range: 2.7 deg at hairpin speeds, 0.8 deg at 80 m/s;
    # 0.37 of the pedals.
    log_std_init: [-2.0, -1.0, -1.0]
    initial_action: [0.0, 0.0, -1.0]   # brake released (pedal a -> (a + 1) / 2)
    reward_scale: 1.0
    episode_steps: 1000      # 20 s
    normalize_obs: true
    # Potential-based shaping towards the centreline (agents.jaxrl.ppo.PPOConfig): without it
    # the policy weaved across the track (lateral errors cost nothing until they end the
    # lap) and 3 seeds x 26 M steps completed no lap; with it the first laps came at ~12 M.
    lateral_shaping_s: 1.0
    updates_per_call: 20
