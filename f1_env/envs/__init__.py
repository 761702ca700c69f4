"""The environment: the functional core (:mod:`.core`), the one rollout (:mod:`.rollout`),
recorded laps (:mod:`.simulate`), closed-loop lap-time gradients (:mod:`.closed_loop`), and the
Gymnasium (:mod:`.gym_env`, :mod:`.vector_env`) and stable-baselines3 (:mod:`.sb3`) adapters.

Imports physics, track and reference. Gymnasium and SB3 are imported only by their adapters.
"""
