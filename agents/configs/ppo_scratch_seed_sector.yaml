# train.py --backend jax --config agents/configs/ppo_scratch_seed_sector.yaml: the shipped
# ppo_scratch_seed_sector driver, PPO from a fresh policy on F1LapScaledSteer-v0 (the base,
# ppo.yaml) with an entropy bonus; what it changes is in docs/training.md.

ppo:
  F1Lap-v0:
    base: ppo.yaml
    ent_coef: 0.005
