"""Training with stable-baselines3 (torch) and the QSS driver's imitation."""
