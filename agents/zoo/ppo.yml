# rl-baselines3-zoo hyperparameters (its format: keyed by env id) for PPO on F1Lap:
#   python -m rl_zoo3.train --algo ppo --env F1LapCommands-v0 --gym-packages f1_env \
#       --conf-file agents/zoo/ppo.yml
# The settings follow agents/configs/sb3.yaml (F1Lap-v0) and
# agents/configs/ppo_seed_sector.yaml (F1LapCommands-v0).
# No VecNormalize: the env scales the observations itself, and the saved zip then drives the
# env under plain PPO.load(...).predict. Rewards are the env's own
# (seconds gained on the QSS reference).

# The raw controls (steer, throttle, brake), one action per 0.02 s step.
F1Lap-v0:
  n_envs: 8
  n_timesteps: !!float 3.6e6
  policy: 'MlpPolicy'
  env_kwargs:
    randomize_start: true
  # A fresh policy would hold half brake (pedal = (a + 1) / 2): start it with the brake released.
  callback:
    - agents.zoo.InitialAction:
        action: [0.0, 0.0, -1.0]
  learning_rate: lin_3e-4
  n_steps: 1024              # per env: 8192 steps per update
  batch_size: 512
  n_epochs: 10
  gamma: 0.999               # horizon ~1000 steps (20 s)
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  # std 0.37: at std 1 random steering leaves the track at once.
  policy_kwargs: "dict(log_std_init=-1.0,
                       ortho_init=True,
                       activation_fn=nn.Tanh,
                       net_arch=dict(pi=[256, 256], vf=[256, 256]))"

# Commands to the QSS driver (lateral target, speed factor, steering offset), each held for
# 10 env steps (0.2 s): the zoo's timesteps count decisions. A zero command is the QSS driver
# on the centreline, which the fresh policy (mean 0) starts as.
F1LapCommands-v0:
  n_envs: 8
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  env_kwargs:
    start: anywhere          # episodes start at a uniformly drawn point of the lap
    crash_forfeit: gain      # a crash forfeits the time gained, not the reference time to go
    randomize_start: true
    max_episode_steps: 100   # decisions: 20 s episodes (gymnasium.make's TimeLimit)
  learning_rate: lin_3e-4
  n_steps: 512               # decisions per env: 4096 per update
  batch_size: 512
  n_epochs: 4
  gamma: 0.98                # per 0.2 s decision: a 10 s horizon
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  # std 0.22: the line target moves 1.3 m and the speed target 2 % per decision.
  policy_kwargs: "dict(log_std_init=-1.5,
                       ortho_init=True,
                       activation_fn=nn.Tanh,
                       net_arch=dict(pi=[64, 64], vf=[64, 64]))"
