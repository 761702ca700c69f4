"""rl-baselines3-zoo hyperparameters for F1Lap (``agents/zoo/ppo.yml``, ``agents/zoo/sac.yml``)
and the one piece the zoo's format cannot express, :class:`InitialAction`.

Train and watch with the zoo's own command lines::

    python -m rl_zoo3.train --algo ppo --env F1LapCommands-v0 --gym-packages f1_env \\
        --conf-file agents/zoo/ppo.yml
    python -m rl_zoo3.enjoy --algo ppo --env F1LapCommands-v0 --gym-packages f1_env \\
        -f logs --no-render
"""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback

from agents.sb3 import training


class InitialAction(BaseCallback):
    """Start a fresh policy at the mean action ``action`` (steer, throttle, brake in [-1, 1]),
    through the bias of its output layer (:func:`agents.sb3.training.set_initial_action`).

    ``F1Lap-v0`` maps a pedal action ``a`` to ``(a + 1) / 2``: a fresh policy (mean 0) holds
    half brake and stops the car before it learns anything. A model that has already trained
    (the zoo's ``--trained-agent``) is left as it is.
    """

    def __init__(self, action: list[float], verbose: int = 0):
        super().__init__(verbose)
        if len(action) != 3 or not all(-1.0 <= float(a) <= 1.0 for a in action):
            raise ValueError(f"action = {action!r}: 3 numbers in [-1, 1] (steer, throttle, brake)")
        self.action = [float(a) for a in action]

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:
            training.set_initial_action(self.model, self.action)

    def _on_step(self) -> bool:
        return True
