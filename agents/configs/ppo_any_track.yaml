# The shipped ppo_any_track driver: the command policy of ppo_seed_sector.yaml trained on
# procedural circuits only (one per env), so that it drives tracks it has never seen; evaluated
# on --track.
#
#   train.py --backend jax --config agents/configs/ppo_any_track.yaml --track gp_circuit

ppo:
  F1Lap-v0:
    base: ppo_seed_sector.yaml
    train_tracks:
      random: 512           # circuits f1_env.track.builtin.random_track(1000000 + i)
      first_seed: 1000000
      n_points: 7001
      # Each side's half width wanders along the lap within 3.5-8 m, as on real circuits.
      widths: varying
