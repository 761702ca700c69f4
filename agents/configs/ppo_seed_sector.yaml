# The shipped ppo_seed_sector driver: PPO whose policy commands the QSS driver (interface:
# qss_commands, F1LapCommands-v0; f1_env.envs.qss_driver.commanded_action). Its action
# (u_line, u_speed, u_steer) in [-1, 1]^3 sets the driver's lateral target 6 m u_line, its speed
# target (1 + 0.1 u_speed) x the reference and a steering offset of 0.1 u_steer of the lock. The
# fresh command policy outputs zero, so training starts from the QSS driver on the centreline;
# exploration moves targets, which the driver's feedback filters.
#
#   train.py --backend jax --config agents/configs/ppo_seed_sector.yaml

ppo:
  F1Lap-v0:
    base: ppo.yaml
    env_kwargs:
      off_track_margin_m: -1.0   # the whole car on the road: the optimal lap's bound
    interface: qss_commands
    action_repeat: 10        # a command holds for 0.2 s
    num_envs: 512
    num_minibatches: 16      # decisions: 512 x 32 x 10 = 164 k env steps per update
    gamma: 0.98              # per 0.2 s decision: 0.998 per env step, a 10 s horizon
    # std 0.22: the line target moves 1.3 m, the speed target 2 %, per decision; steering 0.8 %.
    log_std_init: [-1.5, -1.5, -2.5]
    initial_action: [0.0, 0.0, 0.0]
    episode_steps: 100       # decisions: 20 s
    lateral_shaping_s: 0.0   # the width is what there is to find
