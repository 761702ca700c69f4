# rl-baselines3-zoo hyperparameters (its format: keyed by env id) for SAC on F1Lap:
#   python -m rl_zoo3.train --algo sac --env F1LapCommands-v0 --gym-packages f1_env \
#       --conf-file agents/zoo/sac.yml
# The settings follow agents/configs/sb3.yaml (F1Lap-v0) and
# agents/configs/sac_seed_sector.yaml (F1LapCommands-v0).
# No VecNormalize: the env scales the observations itself, and the saved zip then drives the
# env under plain SAC.load(...).predict. Training rewards are scaled by
# agents.sb3.training.ScaleReward; the logged and evaluated returns stay the env's seconds.

# The raw controls (steer, throttle, brake), one action per 0.02 s step.
F1Lap-v0:
  n_envs: 8
  n_timesteps: !!float 3.2e5
  policy: 'MlpPolicy'
  env_kwargs:
    randomize_start: true
  # Per-step rewards (~1e-3..2e-2 s) nearer the entropy bonus.
  vec_env_wrapper:
    - agents.sb3.training.ScaleReward:
        scale: 10.0
  # The actor's mean starts with the brake nearly released (pedal = (a + 1) / 2).
  callback:
    - agents.zoo.InitialAction:
        action: [0.0, 0.0, -0.9]
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  # At 0.999 creeping to the time limit is worth well below a moderate pace.
  gamma: 0.999
  train_freq: 8              # env-batch steps: 64 transitions, 16 gradient steps
  gradient_steps: 16
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[256, 256])"

# Commands to the QSS driver (lateral target, speed factor, steering offset), each held for
# 20 env steps (0.4 s): the zoo's timesteps count decisions. The fresh actor's mean is zero:
# the QSS driver on the centreline.
F1LapCommands-v0:
  n_envs: 8
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  env_kwargs:
    action_repeat: 20        # env steps per decision
    start: anywhere          # episodes start at a uniformly drawn point of the lap
    crash_forfeit: gain      # a crash forfeits the time gained, not the reference time to go
    randomize_start: true
    max_episode_steps: 50    # decisions: 20 s episodes (gymnasium.make's TimeLimit)
  vec_env_wrapper:
    - agents.sb3.training.ScaleReward:
        scale: 10.0
  learning_rate: !!float 3e-4
  buffer_size: 262144
  learning_starts: 8192
  batch_size: 512
  tau: 0.005
  gamma: 0.95                # per 0.4 s decision: an 8 s horizon
  train_freq: 1              # one gradient step per 8 transitions
  gradient_steps: 1
  ent_coef: 'auto_0.01'
  target_entropy: -6.0       # std ~0.05 of each command (before the tanh)
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[128, 128]))"
