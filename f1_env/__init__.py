"""F1Lap: reinforcement-learning drivers race a 2022-era Formula 1 car against the clock.

``import f1_env; env = gymnasium.make("F1Lap-v0")``. The package is in layers, each importing
only those before it:

* :mod:`f1_env.physics` -- parameters, tyres, powertrain, the bicycle model (pure JAX);
* :mod:`f1_env.track` -- track geometry, lookup arrays, the built-in tracks;
* :mod:`f1_env.reference` -- the car's quasi-steady-state lap (QSS) and its sensitivities;
* :mod:`f1_env.envs` -- the functional environment, the rollout, Gymnasium and SB3 adapters;
* :mod:`f1_env.ocp` -- the minimum-time lap (collocation + IPOPT);
* :mod:`f1_env.viz` -- video and plots (leaves);

and :mod:`f1_env.util` (file writes, progress bars) below them all. Importing ``f1_env``
imports none of them: names are loaded on first use, and ``F1Lap-v0`` and the interface ids
(``F1LapCommands-v0``, ``F1LapScaledSteer-v0``, ``F1LapOneFoot-v0``) are registered with
Gymnasium by string entry points.
Two modules are also attributes of the package, loaded on first use: ``f1_env.tracks`` is
:mod:`f1_env.track.builtin` (``f1_env.tracks.circuit_names()``) and ``f1_env.qss`` is
:mod:`f1_env.reference.qss`.
"""

from __future__ import annotations

import importlib

import f1_env._registration as _registration

__version__ = "0.1.0"

# public name -> the module that defines it
_LAZY = {
    "F1LapEnv": "f1_env.envs.gym_env",
    "F1LapVectorEnv": "f1_env.envs.vector_env",
    "register_envs": "f1_env._registration",
    "Track": "f1_env.track.geometry",
    "Trajectory": "f1_env.envs.simulate",
    "VehicleParams": "f1_env.physics.params",
    "simulate_lap": "f1_env.envs.simulate",
}

# attribute -> the module it names
_MODULES = {
    "tracks": "f1_env.track.builtin",
    "qss": "f1_env.reference.qss",
}

__all__ = [
    "F1LapEnv",
    "F1LapVectorEnv",
    "Track",
    "Trajectory",
    "VehicleParams",
    "qss",
    "simulate_lap",
    "tracks",
]


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
    elif name in _MODULES:
        value = importlib.import_module(_MODULES[name])
    else:
        raise AttributeError(f"module 'f1_env' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY) | set(_MODULES))


_registration.register_envs()
