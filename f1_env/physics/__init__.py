"""The car: parameters, tyres, powertrain, and the bicycle model with its integrator.

Pure ``jax.numpy`` functions of (state, control, params). This layer imports nothing else from
:mod:`f1_env` but :mod:`f1_env.util`; the track reaches it as an argument (an object with
``curvature(s_m)``). It holds no backend hints: a program built from it for a backend (XLA's
CPU runtime, Numba) is shaped where it is built (:mod:`f1_env.accel`).
"""
