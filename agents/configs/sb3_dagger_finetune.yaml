# Hyperparameters of train.py --warm-start qss: RL fine-tuning of a policy that starts as a
# DAgger fit of the QSS driver (agents/imitation.py). Same layout and keys as
# configs/sb3.yaml; critic_warmup_steps holds the actor fixed while the value function (PPO)
# or the critics (SAC) learn the warm-started policy's returns. Small steps (learning rate,
# clip range, KL target, exploration noise) keep RL from undoing the warm start while it
# looks for time the QSS driver leaves on the table.

ppo:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 1000000     # ~7 min at ~2400 steps/s (1 torch thread)
    reward_scale: 1.0
    critic_warmup_steps: 196608   # 12 updates
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    # Adam moves every weight by ~lr per step; at std 0.03 a policy change of 0.01 in the
    # action is already a KL of ~0.05, so the steps must be small: 1e-4 left the first
    # updates at KL 0.2 and slowly undid the warm start.
    learning_rate: 1.0e-5
    n_steps: 2048            # per env: 16384 steps per update
    batch_size: 2048
    n_epochs: 5
    gamma: 0.999
    gae_lambda: 0.95
    clip_range: 0.1
    target_kl: 0.01
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    policy_kwargs:
      log_std_init: -3.5     # std 0.03: ~0.6 deg of steering, 1.5 % of pedal
      ortho_init: true
      activation_fn: tanh
      net_arch:
        pi: [256, 256]
        vf: [256, 256]

sac:
  F1Lap-v0:
    n_envs: 8
    n_timesteps: 100000      # ~15 min at ~110 steps/s (1 torch thread)
    reward_scale: 10.0
    critic_warmup_steps: 60000
    env_kwargs:
      randomize_start: true
    policy: MlpPolicy
    learning_rate: 3.0e-5
    buffer_size: 300000
    learning_starts: 256     # uniform random actions for the first 32 steps of each env
    batch_size: 256
    tau: 0.005
    gamma: 0.99              # 2 s horizon: enough to see a crash coming, short enough to learn fast
    train_freq: 8
    gradient_steps: 16
    # Fixed and small: the warm-started actor's log std is ~-3 (see imitation.fit_policy);
    # an automatic coefficient would widen it towards a target entropy the bang-bang pedals
    # (saturated at +-1 through tanh) can only reach by leaving full throttle.
    ent_coef: 1.0e-4
    policy_kwargs:
      net_arch: [256, 256]
