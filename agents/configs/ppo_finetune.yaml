# PPO that goes on from a trained policy (train.py --backend jax --init PATH, the default
# config there): an SB3 PPO zip such as a DAgger fit of the QSS driver, or a run's best models.
# The network layout comes from the initial model.

ppo:
  F1Lap-v0:
    base: ppo.yaml
    interface: controls      # the initial model's actions are the env's controls
    normalize_obs: false     # the initial model acts on raw observations
    # Smaller steps and noise, so that the first updates keep a policy that already laps.
    num_epochs: 2
    learning_rate: 1.0e-4
    clip_eps: 0.1
    log_std_init: [-3.5, -2.5, -2.5]
    lateral_shaping_s: 0.0   # the width is what there is to find
    # The critic learns the initial policy's returns before the policy moves.
    vf_warmup_updates: 40
