"""Drivers for F1Lap: the QSS baseline and learned (stable-baselines3) drivers."""

from f1_env.envs.qss_driver import DriverGains, QSSDriver

__all__ = ["DriverGains", "QSSDriver"]
