"""Registration of ``F1Lap-v0`` and the interface ids with Gymnasium (``import f1_env``).

The entry points are strings, so registering loads nothing of the environment (Gymnasium
itself is imported: it has no plugin entry points that would find the ids without it).
"""

from __future__ import annotations

ENV_ID = "F1Lap-v0"
ENTRY_POINT = "f1_env.envs.gym_env:F1LapEnv"
VECTOR_ENTRY_POINT = "f1_env.envs.vector_env:F1LapVectorEnv"
# The action interfaces (f1_env.envs.interfaces) as ids of their own: id -> interface name.
INTERFACE_IDS = {
    "F1LapCommands-v0": "qss_commands",
    "F1LapScaledSteer-v0": "scaled_steer",
    "F1LapOneFoot-v0": "one_foot",
}
INTERFACE_ENTRY_POINT = "f1_env.envs.wrappers:make_env"


def register_envs() -> None:
    """Register ``F1Lap-v0`` and the interface ids with Gymnasium (idempotent)."""
    import gymnasium as gym

    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT)
    for env_id, interface in INTERFACE_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id, entry_point=INTERFACE_ENTRY_POINT, kwargs={"interface": interface}
            )
