"""Validation experiments: the package's physics compared against independent numbers.

Pure functions that return numbers. Each experiment says which check of ``docs/physics.md`` it
implements and returns a dict of plain Python floats (or small lists), so tests can assert on it
and ``benchmarks/physics_report.py`` can print it. Nothing here prints or plots.

Predictions are computed independently of the code under test wherever the check is about
that code: closed-form formulas, and NumPy/SciPy re-derivations from the parameter values
(``scipy.interpolate.PchipInterpolator`` for the engine map, ``scipy.optimize.brentq`` for
balances). Simulated results come from :func:`f1_env.physics.dynamics.advance` driven by small JAX
drivers written here, or from :func:`f1_env.envs.simulate.simulate_lap` with the QSS driver.

Modules:

* :mod:`validation.spot_checks` -- #checks and #2-tyre-coefficients: coast-down, a powertrain
  point, peak power, the kinematic steer angle, the tyre peaks.
* :mod:`validation.cornering` -- #6-a-constant-radius-cornering-check: the constant-radius test
  and its predictions.
* :mod:`validation.straight_line` -- #3-one-powertrain: top speed from power against drag;
  0-100 and 0-200 km/h standing starts.
* :mod:`validation.laps` -- #7-a-reference-the-car-can-drive and #integrator: the QSS reference,
  the QSS driver against it, the physics step, the float precision, friction use along a lap.
* :mod:`validation.procedural_tracks` -- the procedural circuits' validity and F1 character
  (``docs/tracks.md``), checked from their points, apart from the generator's own checks.
* :mod:`validation.numpy_model` -- the independent NumPy/SciPy re-derivations they use;
  :mod:`validation.common` -- helpers shared by all of them.
"""
