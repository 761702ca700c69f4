"""F1Lap."""
