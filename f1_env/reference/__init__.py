"""The car's own reference: the quasi-steady-state lap (:mod:`.qss`) and lap-time
sensitivities to the parameters (:mod:`.sensitivity`). Imports physics and track only.
"""
