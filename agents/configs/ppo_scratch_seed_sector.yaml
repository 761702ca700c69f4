# The shipped ppo_scratch_seed_sector driver: PPO from a fresh policy on F1LapScaledSteer-v0,
# the base with an entropy bonus (docs/training.md).
#
#   train.py --backend jax --config agents/configs/ppo_scratch_seed_sector.yaml

ppo:
  F1Lap-v0:
    base: ppo.yaml
    ent_coef: 0.005
