"""Leaves that only read recorded laps: MuJoCo video (:mod:`.render`), matplotlib plots
(:mod:`.plots`). Nothing else in :mod:`f1_env` imports them.
"""
