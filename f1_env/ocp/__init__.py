"""The minimum-time lap of the car on a track: direct collocation on the environment's own
equations, solved by IPOPT through CasADi. Imports physics, track and reference.
"""
