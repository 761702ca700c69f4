"""Minimum-time lap: direct collocation in the spatial domain, solved with IPOPT.

The optimal-control problem (OCP) is posed in progress ``s`` along the centreline:

    minimise  T = int_0^L ds / s_dot(y, s)     subject to   dy/ds = f(y, u, s) / s_dot(y, s)

where ``f`` is the environment's own time derivative :func:`f1_env.physics.dynamics.derivatives`
(not a copy of it) and ``s_dot = (vx cos xi - vy sin xi) / (1 - n kappa)`` its first component.

* **State** ``y`` (10, ``BICYCLE_STATES``): lateral offset ``n``, heading error ``xi``, ``vx``,
  ``vy``, yaw rate, rear wheel speed, load-transfer lag state (the environment's continuous state
  without ``s``), then the road-wheel steer angle, throttle and brake. The steer angle is a state
  because the environment's actuator is rate-limited: its rate is bounded by
  ``steering.max_rate_radps`` and the angle by ``steering.max_angle_rad`` -- the actuator of
  :func:`f1_env.physics.dynamics.substep`. Throttle and brake in [0, 1] are states too, with rates
  up to ``PEDAL_RATE_MAX_1PS`` (full travel in one 50 Hz control step), so that the pedals
  are continuous and a small penalty on the rates (``REG_WEIGHT``) makes them unique where the time
  does not care; the penalty is left out of the reported lap time.
* **Controls** ``u`` (3), piecewise constant per mesh interval: the rates of steer [rad/s],
  throttle and brake [1/s].
* **Tyres** inside the friction ellipse: the demand of each axle *before* eq. (6) caps it
  (:func:`ellipse_utilisation`) is at most ``(1 - grip_margin)^2`` at every collocation point.
  This loses no grip (any capped force is reached with a demand on the ellipse) and keeps IPOPT
  off the kink of the cap, where it otherwise stalls; the dynamics are still
  :func:`f1_env.physics.dynamics.derivatives` with the cap in place.
* **Engine speed** short of the rev limiter's full cut (``rev_limit_rpm + rev_limit_band_rpm -
  REV_MARGIN_RPM``) in the scheduled gear: past it the torque is zero and has no gradient, and
  IPOPT stalls there when a schedule from a slower lap holds a low gear. The limiter's ramp
  (which the environment's car reaches under wheelspin) stays usable.
* **Gear**: the environment's gearbox is a state machine (up at ``upshift_rpm``, down at
  ``downshift_rpm``, a torque cut per shift), not a decision. The OCP holds a *fixed gear
  schedule along s*: the environment's own :func:`f1_env.physics.powertrain.gearbox_update` run at
  the physics rate along the speed-time profile of the previous iterate (first the point-mass
  QSS profile, which is faster in the corners). Each mesh interval carries the gear the engine
  drives through at each collocation point and the mean depth of the torque cut over it
  (``in_shift`` of ``derivatives``, which scales the drive torque by ``1 - in_shift``; the
  engine's inertia is taken through the collocation point's gear). The OCP is re-solved,
  warm-started (IPOPT's warm start from the last solution and its multipliers), until the
  schedule of its own solution makes the same shifts, each within 15 m or 2 mesh intervals
  (:func:`.gears.same_shifts`: a shift between collocation points can otherwise cycle by a
  point or two from round to round for ever, and near the top of a gear that moves the lap by
  milliseconds), at most ``gear_iterations`` solves; whether it got there is
  ``options["gear_schedule_consistent"]``. When the iteration cycles between two schedules
  (each lap implying the other's, a shift a little beyond the tolerance either way), the next
  round is solved with the schedule of the mean of the two laps. When the rounds are spent,
  a lap that grazes a shift speed (a top speed at an upshift speed, an apex at a downshift
  speed, an upshift near top speed, where the car gains speed slowly) may still make the
  shift in one round and not the next, or tens of metres apart, for a change of its speed the
  mesh does not resolve: its schedule counts as its own when it lies, point by point and
  within the same tolerance along the track, between the schedules of the lap's speeds 1 %
  lower and 1 % higher (:func:`.gears.within_shift_speeds`), and
  ``options["gear_shift_speed_grazed"]`` says so. On a mesh of more than 400
  intervals the solve starts from the lap on a mesh twice as coarse, with its gear schedule
  (mesh continuation), and IPOPT's barrier starts small (``mu_init`` 1e-3) so as not to push
  that close guess away from the bounds it touches. A schedule from a slower lap can hold a
  gear into the rev limiter, where IPOPT may stall: the stalled iterate's schedule is then
  tried instead.
* **Track width**: ``-(w_right - edge_margin) <= n <= w_left - edge_margin`` at every collocation
  point (``edge_margin_m`` = half the car's width: the whole car stays on track; negative, down
  to -1 m, lets the centre past the edges: ``solve.TRACK_LIMITS_MARGIN_M`` is the track-limits
  rule's, a car with one tyre on the line), and never more
  than 0.8 of the radius towards the centre of a bend (only a surveyed edge that folds over
  itself in a hairpin reaches that). A surveyed centreline's curvature (``Track.surveyed``) is
  averaged over 10 m (:func:`.guess.mesh_curvature`): a survey's kinks are shorter than the
  mesh resolves and stall IPOPT.
* **Start**: the environment's start (:func:`f1_env.envs.core.reset`): ``s = 0`` on the centreline,
  straight, free-rolling wheels, at the track's start speed (open tracks) or the QSS reference
  speed at ``s = 0`` (closed tracks, a flying lap). The end state is free.

Discretisation: 2-stage Radau IIA collocation (Hairer & Wanner, *Solving ODEs II*, IV.5; order
3, L-stable and stiffly accurate), because the wheel-spin and load-transfer modes are stiff:
their spatial rate reaches ~20 / m at low speed, ~100 per 5 m interval. The objective uses the
same quadrature (weights b = (3/4, 1/4) at c = (1/3, 1)).

The NLP goes to IPOPT (MUMPS) through CasADi callbacks (``grad_f``, ``jac_g``, ``hess_lag``),
with every value and derivative from JAX in float64 (``jax.enable_x64`` for the solve only):
per collocation point ``jax.jacfwd`` and ``jax.hessian`` of ``[dy/ds, 1/s_dot, path
constraints]``, batched with ``vmap`` in fixed chunks of ``_BATCH`` points, the track's grid
padded to the next power of two (one compile per model for every mesh and for tracks of
similar length: every real circuit's grid pads to 8 192 points), assembled here into
block-sparse interval blocks. The defects are linear in an interval's start state, so the
exact Hessian of the Lagrangian is block diagonal in the intervals' own variables.

Replay (:func:`resimulate`): at the limit the car is laterally unstable, so replaying the
OCP's controls open-loop through the environment's physics follows the OCP's line and clock
closely through the first corner and then drifts off the line. With ``tracking``, a
time-varying LQR on the environment's linearised substep adds small corrections to the same
controls and holds the car on the OCP's line and clock over the whole lap.

``model="point_mass"`` is the comparison variant (the counterpart of ``qss`` ``point_mass``):
state ``(n, chi, v)`` with ``chi`` the heading error of the velocity, controls the tyre
acceleration ``(a_t, a_n)`` along and normal to the path, within one friction circle of radius
``mu (m g + downforce) / m`` and with ``m a_t`` at most the engine force in the best gear
(:func:`engine_envelope_n`; no shift interrupts); drag as in the bicycle.

Results are cached on disk (:func:`cache_dir`), keyed by a hash of the track arrays, the
parameters, the model and the mesh options.
Verdict (:func:`.rounds.settle`): the lap handed back is the last solved gear schedule's,
unless an earlier round lapped faster (then the fastest round, with its own consistency);
it is ``converged`` only if IPOPT converged and the lap is no slower than the QSS reference
of the same car on the centreline (a feasible lap of the same problem, with the default
start; ``/ (1 - grip_margin)`` for the grip the OCP leaves unused). A slower lap is a local
optimum: ``converged`` is False and ``status`` says ``Slower_Than_QSS_Reference`` and why.

The package, by concern: :mod:`.model` (the equations and constants), :mod:`.nlp` (the
collocation NLP and its JAX kernels), :mod:`.ipopt` (CasADi glue), :mod:`.gears` (the gear
schedule), :mod:`.inputs` (the checks of the arguments), :mod:`.guess` (the mesh's curvature,
the bounds and the warm start), :mod:`.rounds` (the gear rounds and the verdict),
:mod:`.solve` (:func:`min_time_lap`), :mod:`.result` (:class:`OptimalLap`),
:mod:`.tracking` (:func:`resimulate`) and :mod:`.cache`. Imports physics, track and reference.
"""

from f1_env.ocp.cache import cache_dir
from f1_env.ocp.model import (
    DEFAULT_DS_M,
    MODELS,
    engine_envelope_n,
    spatial_derivatives,
    time_derivatives,
)
from f1_env.ocp.nlp import ellipse_utilisation
from f1_env.ocp.result import OptimalLap
from f1_env.ocp.solve import min_time_lap
from f1_env.ocp.tracking import TrackingWeights, resimulate

__all__ = [
    "DEFAULT_DS_M",
    "MODELS",
    "OptimalLap",
    "TrackingWeights",
    "cache_dir",
    "ellipse_utilisation",
    "engine_envelope_n",
    "min_time_lap",
    "resimulate",
    "spatial_derivatives",
    "time_derivatives",
]
