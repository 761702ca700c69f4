"""What ``evaluate.py`` computes from recorded laps: metrics (:mod:`.metrics`, the keys of
``metrics.json``) and the report (:mod:`.report`). Plain functions of trajectories and dicts;
imports the environment's layers only.
"""
