"""Drivers for F1Lap: the QSS baseline and learned (stable-baselines3) drivers."""

from agents.qss_driver import DriverGains, QSSDriver

__all__ = ["DriverGains", "QSSDriver"]
