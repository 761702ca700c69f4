# Hyperparameters of train.py, keyed by algorithm then env id (rl-baselines3-zoo layout).
# Run keys: n_envs, n_timesteps, reward_scale, env_kwargs; every other key is a keyword of
# the stable-baselines3 algorithm. learning_rate "lin_X" decays linearly from X to 0.
#
# The env's "qss_delta" reward is the time gained on the QSS reference per 20 ms step (~1e-3 s);
# reward_scale multiplies it during training only. A lap is ~2500 steps, hence gamma near 1.

ppo:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 6000000
    reward_scale: 10.0
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    learning_rate: lin_3.0e-4
    n_steps: 1024            # per env: 8192 steps per update
    batch_size: 512
    n_epochs: 10
    gamma: 0.999
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      log_std_init: -1.0     # std 0.37: random steering at std 1 leaves the track at once
      ortho_init: true
      activation_fn: tanh
      net_arch:
        pi: [256, 256]
        vf: [256, 256]

sac:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 300000
    reward_scale: 10.0
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    learning_rate: 3.0e-4
    buffer_size: 300000
    learning_starts: 10000
    batch_size: 256
    tau: 0.005
    gamma: 0.995
    train_freq: 8            # env-batch steps between updates: 64 transitions with 8 envs
    gradient_steps: 16       # 1 gradient step per 4 transitions
    ent_coef: auto
    policy_kwargs:
      net_arch: [256, 256]
