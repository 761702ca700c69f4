"""The car: parameters, tyres, powertrain, and the bicycle model with its integrator.

Pure ``jax.numpy`` functions of (state, control, params). This layer imports nothing else from
:mod:`f1_env`; the track reaches it as an argument (an object with ``curvature(s_m)``).
"""
