# Hyperparameters of train.py --backend jax --config agents/configs/ppo_any_track.yaml: the
# command policy of agents/configs/ppo_seed_sector.yaml trained on procedural circuits only (one per
# env, train_tracks), so that it drives tracks it has never seen: evaluated on --track.
#
# PPO whose
# policy commands the QSS driver (interface: qss_commands; f1_env.envs.qss_driver.commanded_action) instead of
# the pedals and the wheel. Its action (u_line, u_speed, u_steer) in [-1, 1]^3 sets the
# driver's lateral target n* = 6 m u_line, its speed target (1 + 0.1 u_speed) x the reference
# and a steering offset of 0.1 u_steer of the lock. The fresh command policy outputs zero: it
# starts as the QSS driver on the centreline (50.25 s on seed_sector) and RL moves the line
# and the pace. Exploration noise moves targets, which the driver's feedback filters, so it
# does not throw the car off at 300 km/h. The exported SB3 model records its action map
# (F1LapCommands-v0), and drives that env under plain SB3.

ppo:
  F1Lap-v0:
    n_timesteps: 100000000
    train_tracks:
      random: 512           # circuits f1_env.track.builtin.random_track(1000000 + i), one per env
      first_seed: 1000000
      n_points: 7001
      # Each side's half width wanders along the lap within 3.5-8 m, as on real circuits: with
      # one width a lap the edge observations are tied to each other and a real circuit's
      # asymmetric, changing road is outside everything the policy has seen.
      widths: varying
    env_kwargs:
      start: anywhere
      crash_forfeit: gain
      crash_penalty_s: 10.0
      randomize_start: true
      # The whole car on the road (its centre 1 m inside the edges), the optimal lap's bound;
      # the env's own rule (centre up to 1 m beyond an edge) let the policy run 5.6 s of the
      # lap with its centre off the road and gain width the optimal lap is not given.
      off_track_margin_m: -1.0
    interface: qss_commands
    action_repeat: 10        # a command holds for 0.2 s
    num_envs: 512
    num_steps: 32            # decisions: 512 x 32 x 10 = 164 k env steps per update
    num_epochs: 4
    num_minibatches: 16
    learning_rate: 3.0e-4
    anneal_lr: true
    gamma: 0.98              # per 0.2 s decision: 0.998 per env step, a 10 s horizon
    gae_lambda: 0.95
    clip_eps: 0.2
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    pi_hidden: [64, 64]
    vf_hidden: [64, 64]
    activation: tanh
    # std 0.22: the line target moves 1.3 m, the speed target 2 %, per step (white noise at
    # 50 Hz, which the driver's pure-pursuit and speed loops average out); steering 0.8 %.
    log_std_init: [-1.5, -1.5, -2.5]
    initial_action: [0.0, 0.0, 0.0]
    reward_scale: 1.0
    episode_steps: 100       # decisions: 20 s
    normalize_obs: true
    lateral_shaping_s: 0.0
    updates_per_call: 20
