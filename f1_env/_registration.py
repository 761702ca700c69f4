"""Registration of ``F1Lap-v0`` with Gymnasium, without importing Gymnasium first.

The entry points are strings, so registering loads nothing of the environment. Gymnasium 1.x
has no plugin entry points: if it is not imported yet, a one-shot import hook registers the
env as soon as it is (``import f1_env`` stays light for code that only needs the physics).
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

ENV_ID = "F1Lap-v0"
ENTRY_POINT = "f1_env.envs.gym_env:F1LapEnv"
VECTOR_ENTRY_POINT = "f1_env.envs.vector_env:F1LapVectorEnv"


def register_envs() -> None:
    """Register ``F1Lap-v0`` with Gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT)


class _RegisterOnImport(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps Gymnasium's own loader so that registration follows it."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register_envs()

        spec.loader.exec_module = exec_then_register
        return spec


def register_when_gymnasium_loads() -> None:
    if "gymnasium" in sys.modules:
        register_envs()
    elif not any(isinstance(f, _RegisterOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterOnImport())
