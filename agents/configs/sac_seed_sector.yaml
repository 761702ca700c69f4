# The shipped sac_seed_sector driver and the base of the JAX SAC (train.py --backend jax
# --algo sac; agents/jaxrl/sac.py): SAC whose policy commands the QSS driver, as
# ppo_seed_sector.yaml does for PPO (interface: qss_commands). The fresh actor's mean is zero:
# it starts as the QSS driver on the centreline. Every key but the run keys of ppo.yaml is a
# field of agents.jaxrl.sac.SACConfig; docs/training.md says what the values were measured
# against.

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
    action_repeat: 20        # a command holds for 0.4 s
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
    pi_hidden: [64, 64]      # small networks: the updates dominate the time
    qf_hidden: [128, 128]
    log_std_init: [-2.0, -2.0, -3.0]
    initial_action: [0.0, 0.0, 0.0]
    # Critic-only updates first: an actor trained on young critics drives the car off its line.
    critic_warmup_updates: 2500
    episode_steps: 50        # decisions: 20 s
    normalize_obs: true
    updates_per_call: 200
