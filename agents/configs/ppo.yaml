# The JAX PPO (train.py --backend jax; agents/jaxrl/ppo.py), keyed by algorithm then env id: the
# base of every PPO file here. Its own run learns from a fresh policy on F1LapScaledSteer-v0
# (docs/training.md says what each choice was measured against).
#
# Run keys: n_timesteps (default budget [env steps] per seed), env_kwargs (keywords of
# f1_env.envs.core.make_params for the training envs; evaluation uses the standard start with
# randomize_start) and train_tracks. Every other key is a field of agents.jaxrl.ppo.PPOConfig.
# Loaded, checked and merged with overrides (base: ppo.yaml) by agents.configs.

ppo:
  F1Lap-v0:
    n_timesteps: 100000000
    env_kwargs:
      # Episodes from anywhere on the track at the reference speed there: every corner is met
      # from the first update.
      start: anywhere
      # A crash forfeits the time gained in the episode so far plus a bounded penalty, so that
      # neither crawling nor overspeeding into a braking zone pays.
      crash_forfeit: gain
      crash_penalty_s: 10.0
      randomize_start: true
    # Steering scaled by min(1, 25 m/s / v): its noise shrinks as the car's response grows.
    interface: scaled_steer
    num_envs: 1024
    num_steps: 32            # 32 768 samples per update
    num_epochs: 4
    num_minibatches: 32      # 128 gradient steps per update
    learning_rate: 3.0e-4
    anneal_lr: true
    # A 10 s horizon at 50 Hz, longer than a braking zone: stopping costs as much as a crash.
    gamma: 0.998
    gae_lambda: 0.95
    clip_eps: 0.2
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    pi_hidden: [64, 64]
    vf_hidden: [64, 64]
    activation: tanh
    log_std_init: [-2.0, -1.0, -1.0]   # std 0.14 of the scaled steering, 0.37 of the pedals
    initial_action: [0.0, 0.0, -1.0]   # brake released (pedal a -> (a + 1) / 2)
    reward_scale: 1.0
    episode_steps: 1000      # 20 s, truncated and bootstrapped: a time limit is no free exit
    normalize_obs: true
    # Potential-based shaping towards the centreline (PPOConfig): the width stays free to use,
    # weaving across it does not.
    lateral_shaping_s: 1.0
    updates_per_call: 20
