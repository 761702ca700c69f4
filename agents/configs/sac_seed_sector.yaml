# Hyperparameters of train.py --backend jax --algo sac (agents/jaxrl/sac.py): SAC whose policy
# commands the QSS driver, as agents/configs/ppo_seed_sector.yaml does for PPO (interface: qss_commands; see
# f1_env.envs.qss_driver.commanded_action). Its action (u_line, u_speed, u_steer) in (-1, 1)^3
# sets the driver's lateral target n* = 6 m u_line, its speed target (1 + 0.1 u_speed) x the
# reference and a steering offset of 0.1 u_steer of the lock. The fresh actor's mean is zero:
# it starts as the QSS driver on the centreline (50.25 s on seed_sector).

sac:
  F1Lap-v0:
    n_timesteps: 20000000
    env_kwargs:
      start: anywhere
      crash_forfeit: gain
      crash_penalty_s: 10.0
      randomize_start: true
      off_track_margin_m: -1.0   # the whole car on the road, as for the PPO command policy
    interface: qss_commands
    # A command holds for 0.4 s. At 0.2 s (gamma 0.98, 100-decision episodes) the lap got
    # slower after the critics' warm-up and stayed above the QSS driver's for 6 M steps.
    action_repeat: 20
    num_envs: 64             # transitions per iteration
    gradient_steps: 8        # one update per 8 transitions
    batch_size: 512
    buffer_size: 262144
    learning_starts: 8192
    learning_rate: 3.0e-4    # critics and entropy coefficient
    actor_learning_rate: 1.0e-4
    anneal_actor_lr: true
    gamma: 0.95              # per 0.4 s decision: an 8 s horizon
    tau: 0.005
    init_alpha: 0.01
    target_entropy: -6.0     # std ~0.05 of each command (before the tanh)
    reward_scale: 10.0
    max_grad_norm: 10.0
    # 64-wide actor, 128-wide critics: with 256x256 networks (SB3's default) training ran
    # at 7.7 k env steps/s here, against 21 k.
    pi_hidden: [64, 64]
    qf_hidden: [128, 128]
    log_std_init: [-2.0, -2.0, -3.0]
    initial_action: [0.0, 0.0, 0.0]
    # 2 500 iterations (3.2 M env steps) of critic-only updates: an actor trained on the
    # young critics drove the car off its line (laps 1-2 s slower, then crashes).
    critic_warmup_updates: 2500
    episode_steps: 50        # decisions: 20 s
    normalize_obs: true
    updates_per_call: 200
