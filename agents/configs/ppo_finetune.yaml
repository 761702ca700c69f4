# Hyperparameters of train.py --backend jax --init PATH: PPO that goes on from a trained
# policy (an SB3 PPO zip, e.g. the QSS driver's DAgger fit agents/pretrained/ppo_seed_sector.zip,
# or the best models of a fresh-policy run). Same keys as agents/configs/ppo.yaml; the network
# layout comes from the initial model.
#
# Differences from learning from a fresh policy:
# - normalize_obs: false, since the initial model acts on raw observations (a running
#   normalisation would change what it does);
# - vf_warmup_updates: the critic learns the initial policy's returns before the policy moves;
# - smaller exploration noise and learning rate, so that the first updates do not throw away
#   a policy that already laps at ~80 m/s mean speed;
# - no lateral shaping: the width is what there is to find.

ppo:
  F1Lap-v0:
    n_timesteps: 100000000
    env_kwargs:
      start: anywhere
      crash_forfeit: gain
      crash_penalty_s: 10.0
      randomize_start: true
    num_envs: 1024
    num_steps: 32
    num_epochs: 2             # half the SB3-sized (256x256) updates: they dominate the time
    num_minibatches: 32
    learning_rate: 1.0e-4
    anneal_lr: true
    gamma: 0.998
    gae_lambda: 0.95
    clip_eps: 0.1
    vf_coef: 0.5
    ent_coef: 0.0
    max_grad_norm: 0.5
    log_std_init: [-3.5, -2.5, -2.5]
    reward_scale: 1.0
    episode_steps: 1000
    normalize_obs: false
    lateral_shaping_s: 0.0
    vf_warmup_updates: 40
    updates_per_call: 20
