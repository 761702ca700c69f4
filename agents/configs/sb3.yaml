# stable-baselines3 training (train.py, --backend sb3) from a fresh policy, keyed by algorithm
# then env id: the base of sb3_dagger_finetune.yaml.
#
# Run keys (agents.sb3.training.RunSettings): n_envs (batched envs, one vmap-ed JAX step),
# n_timesteps (default budget [env steps]), reward_scale (training reward = env reward x scale;
# the saved model is unaffected), env_kwargs (F1LapEnv keywords other than the track),
# initial_action (the untrained policy's mean steer/throttle/brake in [-1, 1]),
# critic_warmup_steps. Every other key is a keyword of the SB3 algorithm; learning_rate "lin_X"
# decays linearly from X to 0 over the run. Loaded and checked by agents.configs.
#
# Reward "qss_delta": time gained on the QSS reference per 20 ms step (~1e-3 s); a crash costs
# the reference time still to go + 5 s (up to ~55 s). A lap is ~2500 steps, hence gamma near 1.
# initial_action releases the brake: the env maps a pedal action a to (a + 1) / 2, so a fresh
# policy (mean 0) would hold half brake and stop the car before it learns anything.

ppo:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 3600000
    # PPO normalises advantages, so the scale only sets the value targets, and the gradient
    # clip is shared by the policy and value nets: raw seconds keep the value gradient in check.
    reward_scale: 1.0
    initial_action: [0.0, 0.0, -1.0]
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    learning_rate: lin_3.0e-4
    n_steps: 1024            # per env: 8192 steps per update
    batch_size: 512
    n_epochs: 10
    gamma: 0.999             # horizon ~1000 steps (20 s)
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      log_std_init: -1.0     # std 0.37: at std 1 random steering leaves the track at once
      ortho_init: true
      activation_fn: tanh
      net_arch:
        pi: [256, 256]
        vf: [256, 256]

sac:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 320000
    # Brings per-step rewards (~1e-3..2e-2 s) nearer the entropy bonus; Q targets stay
    # within ~-550 (a crash at the start).
    reward_scale: 10.0
    initial_action: [0.0, 0.0, -0.9]
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    learning_rate: 3.0e-4
    buffer_size: 1000000
    learning_starts: 2000    # uniform random actions first (they average half brake)
    batch_size: 256
    tau: 0.005
    # Creeping to the time limit costs ~0.02 s per step, 0.02 / (1 - gamma) discounted: at
    # 0.999 that is -20 s, well below a moderate pace, so creeping does not pay.
    gamma: 0.999
    # One gradient step per 4 transitions: train_freq counts env-batch steps (8 envs -> 64
    # transitions per update round).
    train_freq: 8
    gradient_steps: 16
    ent_coef: auto
    policy_kwargs:
      net_arch: [256, 256]
