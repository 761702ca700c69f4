# RL fine-tuning after train.py --warm-start qss (the default config there): a policy that starts
# as a DAgger fit of the QSS driver (agents/sb3/imitation.py). critic_warmup_steps holds the
# actor fixed while the value function (PPO) or the critics (SAC) learn the warm-started
# policy's returns; small steps (learning rate, clip range, KL target, exploration noise) keep
# RL from undoing the warm start while it looks for time the QSS driver leaves on the table.

ppo:
  F1Lap-v0:
    base: sb3.yaml
    n_timesteps: 1000000
    critic_warmup_steps: 196608   # 12 updates
    initial_action: null     # the DAgger fit sets the policy
    # At std 0.03 a policy change of 0.01 in the action is already a KL of ~0.05: small steps.
    learning_rate: 1.0e-5
    n_steps: 2048            # per env: 16384 steps per update
    batch_size: 2048
    n_epochs: 5
    clip_range: 0.1
    target_kl: 0.01
    policy_kwargs:
      log_std_init: -3.5     # std 0.03: ~0.6 deg of steering, 1.5 % of pedal

sac:
  F1Lap-v0:
    base: sb3.yaml
    n_timesteps: 100000
    critic_warmup_steps: 60000
    initial_action: null     # the DAgger fit sets the policy
    learning_rate: 3.0e-5
    buffer_size: 300000
    learning_starts: 256     # uniform random actions for the first 32 steps of each env
    gamma: 0.99              # 2 s horizon: enough to see a crash coming, short enough to learn fast
    # Fixed and small: the warm-started actor's log std is ~-3 (imitation.fit_policy); an
    # automatic coefficient would widen it towards a target entropy the bang-bang pedals can
    # only reach by leaving full throttle.
    ent_coef: 1.0e-4
