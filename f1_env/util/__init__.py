"""Small helpers with no physics: atomic file writes (:mod:`.atomic`), progress bars
(:mod:`.progress`). Any layer may import them; they import nothing from :mod:`f1_env`.
"""
