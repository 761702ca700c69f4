"""Train a PPO or SAC driver on F1Lap-v0.

    python train.py --algo ppo --track seed_sector --timesteps 6000000 --seed 0 \\
        --out runs/ppo_seed_sector_seed0 --config agents/configs/sb3.yaml

Hyperparameters come from ``--config`` (keyed by algorithm, then env id; see
:mod:`agents.sb3.training`). The run writes into ``--out``:

* ``tb/``                  TensorBoard logs (``tensorboard --logdir DIR/tb``)
* ``checkpoints/``         a model every ``--checkpoint-freq`` steps (SAC: and its replay buffer)
* ``best_model.zip``       best evaluation so far (lap completion rate, then lap time)
* ``final_model.zip``      the model at the end of the run
* ``run.json``             arguments, hyperparameters, versions, timing, last and best evaluation

``--warm-start qss`` starts RL from a fit of the QSS driver instead of a fresh policy: DAgger
(:func:`agents.sb3.imitation.dagger`) with ``--dagger-rounds`` rounds, then RL with the
fine-tuning hyperparameters of ``agents/configs/sb3_dagger_finetune.yaml`` (the default
``--config`` then), which first train the value function / critics with the actor held
(``critic_warmup_steps``). The warm-started policy is evaluated before RL and competes for
``best_model.zip``; ``--timesteps 0`` stops after the warm start. The shipped drivers are
made this way::

    python train.py --algo ppo --warm-start qss --out runs/ppo_ft
    python train.py --algo sac --warm-start qss --out runs/sac_ft --eval-freq 10000

``--resume CHECKPOINT.zip`` continues a run from a checkpoint up to ``--timesteps`` in total,
with the checkpoint's hyperparameters (the config still gives the env settings and reward
scale); TensorBoard continues the same run and ``best_model.zip`` is only replaced by a better
evaluation than the one recorded in ``--out/run.json``.
Bad input (unknown algorithm or track, bad config, unwritable ``--out``, unreadable checkpoint)
exits with code 2 and a one-line message, before anything is written.
"""

from __future__ import annotations

from agents.cli import Args, UsageError, console_main, main, parse_args  # noqa: F401

if __name__ == "__main__":
    console_main()
