"""F1Lap: reinforcement-learning drivers race a 2022-era Formula 1 car against the clock.

``import f1_env; env = gymnasium.make("F1Lap-v0")``. The physics is pure JAX
(:mod:`f1_env.dynamics`), the reference is the car's own quasi-steady-state lap
(:mod:`f1_env.qss`), and :mod:`f1_env.core` is the functional environment.
"""

from f1_env import qss, tracks
from f1_env.env import F1LapEnv, F1LapVectorEnv, register_envs
from f1_env.params import VehicleParams
from f1_env.simulate import Trajectory, simulate_lap
from f1_env.track import Track

register_envs()

__all__ = ["F1LapEnv", "F1LapVectorEnv", "Track", "Trajectory", "VehicleParams", "qss",
           "simulate_lap", "tracks"]
__version__ = "0.1.0"
