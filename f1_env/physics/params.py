"""Vehicle parameters: one frozen, typed pytree, grouped by subsystem.

Defaults are the seed car (a 2022-era F1 car) with the project's decisions applied
(``docs/physics.md#parameters``; the reasons in "Departures from the original notebook, and why"):

* CoG 1.95 m behind the front axle and 1.30 m ahead of the rear axle: 40 % front / 60 % rear.
* Magic-formula coefficients with the lateral peak at 6.5 deg and the longitudinal peak at a
  slip ratio of 0.10 (``D = mu * Fz`` as in the seed).
* The engine map and the gears are the only powertrain; there is no power or speed cap.
* Both axles brake; full pedal is the largest total torque at which neither axle exceeds its
  peak torque.

All quantities are SI (m, kg, s, N, rad); engine speeds are in rpm because engine maps are.
Every float field (and every element of the array fields) is a differentiable pytree leaf.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np

G_MPS2 = 9.81


def _register(cls):
    """Register a frozen dataclass as a pytree whose unflatten skips ``__init__``.

    Validation lives in ``__post_init__`` and runs when a user builds or replaces parameters;
    pytrees that JAX rebuilds (tracers, batches, gradients) are not parameter sets to validate.
    """
    names = tuple(f.name for f in dataclasses.fields(cls))

    def flatten_with_keys(obj):
        return [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in names], None

    def flatten(obj):
        return [getattr(obj, n) for n in names], None

    def unflatten(_, children):
        obj = object.__new__(cls)
        for n, c in zip(names, children):
            object.__setattr__(obj, n, c)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def _concrete(value: Any) -> bool:
    """True when ``value`` is a plain number/array (not a tracer or a pytree placeholder)."""
    if isinstance(value, (bool, int, float, np.ndarray, np.generic)):
        return True
    return isinstance(value, jax.Array) and not isinstance(value, jax.core.Tracer)


def _check(owner: str, name: str, value: Any, ok, rule: str) -> None:
    if not _concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or not np.all(ok(arr)):
        raise ValueError(f"{owner}.{name} = {value!r} is not physical: must be {rule}")


def _positive(owner, obj, *names):
    for n in names:
        _check(owner, n, getattr(obj, n), lambda a: np.all(a > 0), "> 0")


# The heaviest car the model takes: a lorry, 60 times an F1 car. The reference lap and the time
# limit of a heavier one run past what the environment's float32 clock can count.
MAX_MASS_KG = 5.0e4
_ARRAY_FIELDS = frozenset({"engine_rpm", "engine_torque_nm", "gear_ratios"})


def _coerce_fields(obj) -> None:
    """Check that every field is a number or a numeric array, naming the field otherwise.

    Lists and tuples of numbers are accepted for the array fields (breakpoints, ratios) and
    become arrays; NumPy arrays are copied read-only, so that the frozen parameters cannot be
    edited in place. JAX tracers and abstract values pass unchecked (parameters built inside
    ``jit``/``grad``).
    """
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, (jax.core.Tracer, jax.ShapeDtypeStruct)):
            continue
        if isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{owner}.{f.name} = {value!r}: must be a number, not a bool")
        if isinstance(value, (int, float, np.integer, np.floating)):
            continue
        if isinstance(value, (list, tuple)) and f.name in _ARRAY_FIELDS:
            value = np.asarray(value) if value else np.zeros(0)
        if isinstance(value, (np.ndarray, jax.Array)) and value.dtype.kind in "iuf":
            if isinstance(value, np.ndarray):
                value = np.array(value)  # a private copy, then frozen
                value.flags.writeable = False
                object.__setattr__(obj, f.name, value)
            continue
        original = getattr(obj, f.name)
        what = (
            f"a {type(original).__name__} with non-numeric items"
            if isinstance(original, (list, tuple))
            else f"an array of {value.dtype}"
            if isinstance(value, (np.ndarray, jax.Array))
            else type(value).__name__
        )
        kind = (
            "a 1-D array (or list) of numbers"
            if f.name in _ARRAY_FIELDS
            else ("a number (int, float, or a NumPy/JAX array of them)")
        )
        raise TypeError(f"{owner}.{f.name} = {original!r}: must be {kind}, got {what}")


def _skip(obj) -> bool:
    _coerce_fields(obj)
    return not all(_concrete(getattr(obj, f.name)) for f in dataclasses.fields(obj))


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Chassis:
    """Rigid chassis of the bicycle model (docs/physics.md#parameters, #1-weight-distribution)."""

    mass_kg: float = 830.0  # car + driver + mid-stint fuel
    yaw_inertia_kgm2: float = 1350.0
    cog_to_front_m: float = 1.95  # a: CoG -> front axle
    cog_to_rear_m: float = 1.30  # b: CoG -> rear axle
    cog_height_m: float = 0.32  # longitudinal load transfer m*a_x*h/L
    load_transfer_lag_s: float = 0.05  # first-order lag on a_x for the load transfer
    gravity_mps2: float = G_MPS2
    # Lateral load transfer m a_y h / track, split front/rear: it costs grip only with a load-
    # sensitive tyre (Tyre.load_sensitivity < 0; tyre.peak_mu), the axle's two tyres sharing
    # its load unequally.
    track_width_m: float = 1.6
    lateral_transfer_front: float = 0.5

    def __post_init__(self):
        if _skip(self):
            return
        _positive(
            "Chassis",
            self,
            "mass_kg",
            "yaw_inertia_kgm2",
            "cog_to_front_m",
            "cog_to_rear_m",
            "load_transfer_lag_s",
            "gravity_mps2",
            "track_width_m",
        )
        _check(
            "Chassis", "mass_kg", self.mass_kg, lambda a: a <= MAX_MASS_KG, f"<= {MAX_MASS_KG:g} kg"
        )
        _check("Chassis", "cog_height_m", self.cog_height_m, lambda a: a >= 0, ">= 0")
        _check(
            "Chassis",
            "lateral_transfer_front",
            self.lateral_transfer_front,
            lambda a: (a >= 0) & (a <= 1),
            "in [0, 1]",
        )

    @property
    def wheelbase_m(self):
        return self.cog_to_front_m + self.cog_to_rear_m


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Aero:
    """Downforce and drag, both proportional to the square of the longitudinal speed (eq. 4)."""

    air_density_kgpm3: float = 1.225
    downforce_area_m2: float = 3.5  # C_L * A, downforce positive
    drag_area_m2: float = 1.1  # C_D * A
    balance_front: float = 0.45  # share of the downforce on the front axle
    # DRS (docs/physics.md#drs): where a track's DRS zones allow it and the brake pedal is
    # released, the rear-wing flap opens and cuts the drag by this fraction, and the downforce
    # by drs_downforce_loss (all of it taken off the rear axle). The default car has no DRS.
    drs_drag_reduction: float = 0.0
    drs_downforce_loss: float = 0.0

    def __post_init__(self):
        if _skip(self):
            return
        _positive("Aero", self, "air_density_kgpm3")
        _check("Aero", "downforce_area_m2", self.downforce_area_m2, lambda a: a >= 0, ">= 0")
        _check("Aero", "drag_area_m2", self.drag_area_m2, lambda a: a >= 0, ">= 0")
        _check(
            "Aero", "balance_front", self.balance_front, lambda a: (a >= 0) & (a <= 1), "in [0, 1]"
        )
        for n in ("drs_drag_reduction", "drs_downforce_loss"):
            _check("Aero", n, getattr(self, n), lambda a: (a >= 0) & (a < 1), "in [0, 1)")
        if np.ndim(self.drs_downforce_loss) == 0 and np.ndim(self.balance_front) == 0:
            if float(self.drs_downforce_loss) > 1.0 - float(self.balance_front):
                raise ValueError(
                    f"Aero.drs_downforce_loss = {self.drs_downforce_loss!r} is more than the "
                    f"rear axle's share of the downforce, 1 - balance_front = "
                    f"{1.0 - float(self.balance_front):.3f}: DRS only unloads the rear wing"
                )


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Tyre:
    """Pacejka magic formula, eq. (5), with D = mu(Fz) * Fz; one axle = one tyre.

    Peak positions with these coefficients (E = 0): lateral at tan(pi/(2 C_y)) / B_y = 6.5 deg,
    longitudinal at tan(pi/(2 C_x)) / B_x = 0.100 slip ratio. Past the peak the force falls
    towards D * sin(C * pi / 2): 0.76 D laterally and 0.52 D longitudinally (race-tyre roll-off;
    docs/physics.md#tyres, #2-tyre-coefficients).
    """

    mu: float = 1.7
    b_long: float = 14.02
    c_long: float = 1.65
    e_long: float = 0.0
    b_lat: float = 16.64
    c_lat: float = 1.45
    e_lat: float = 0.0
    # Load sensitivity (Pacejka's p_Dy2): the peak friction at axle load Fz is
    # mu (1 + load_sensitivity (Fz - nominal_load_n) / nominal_load_n) (tyre.peak_mu). 0: mu at
    # every load, as in eq. (5).
    load_sensitivity: float = 0.0
    nominal_load_n: float = 8000.0

    def __post_init__(self):
        if _skip(self):
            return
        _positive("Tyre", self, "mu", "b_long", "c_long", "b_lat", "c_lat", "nominal_load_n")
        _check(
            "Tyre",
            "load_sensitivity",
            self.load_sensitivity,
            lambda a: (a > -0.5) & (a <= 0.0),
            "in (-0.5, 0] (grip per unit load falls with load)",
        )
        for n in ("c_long", "c_lat"):
            _check("Tyre", n, getattr(self, n), lambda a: a < 2, "< 2 (a peaked curve)")
        for n in ("e_long", "e_lat"):
            _check("Tyre", n, getattr(self, n), lambda a: a <= 1, "<= 1")


def _engine_rpm():
    return np.array([1500.0, 3000.0, 5000.0, 7000.0, 9000.0, 10500.0, 12000.0, 13500.0, 15000.0])


def _engine_torque():
    return np.array([300.0, 410.0, 470.0, 510.0, 540.0, 560.0, 555.0, 510.0, 410.0])


def _gear_ratios():
    return np.array([12.0, 9.0, 7.0, 5.8, 4.9, 4.3, 3.8])


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Powertrain:
    """Engine map (PCHIP, clipped), 7-speed gearbox (final drive folded in), rear-wheel drive.

    Below ``idle_rpm`` the clutch slips: the engine delivers the torque of ``idle_rpm``.
    Above ``rev_limit_rpm`` the limiter cuts the torque to zero over ``rev_limit_band_rpm``.
    """

    engine_rpm: np.ndarray = dataclasses.field(default_factory=_engine_rpm)
    engine_torque_nm: np.ndarray = dataclasses.field(default_factory=_engine_torque)
    gear_ratios: np.ndarray = dataclasses.field(default_factory=_gear_ratios)
    upshift_rpm: float = 13800.0
    downshift_rpm: float = 9500.0
    shift_time_s: float = 0.050  # torque interrupt per shift (its area: see shift_ramp_s)
    # The cut ramps the torque out and back in over this time at each end (zero in between),
    # so that it loses what a shift_time_s cut does while its timing moves smoothly.
    shift_ramp_s: float = 0.005
    rev_limit_rpm: float = 15000.0
    rev_limit_band_rpm: float = 400.0
    idle_rpm: float = 3500.0
    efficiency: float = 0.93  # engine -> rear axle
    wheel_radius_m: float = 0.33
    rear_wheel_inertia_kgm2: float = 1.2  # rear axle: both wheels
    engine_inertia_kgm2: float = 0.02  # crank, clutch and MGU-K; seen at the wheels x ratio^2
    # MGU-K (docs/physics.md#mgu-k): adds up to this power at the crankshaft as it deploys
    # (in the environment and the QSS reference it deploys with the throttle); the minimum-time
    # lap draws at most mguk_energy_per_lap_j per lap from the energy store (the 2022 rules'
    # 4 MJ), where it gains most, besides what the MGU-H recovers, mguh_recovery x the ICE's
    # power, and passes to the MGU-K directly (not limited). The default car has no MGU-K.
    mguk_power_w: float = 0.0
    mguk_energy_per_lap_j: float = 4.0e6
    mguh_recovery: float = 0.0

    def __post_init__(self):
        if _skip(self):
            return
        ratios = self._check_maps()
        self._check_scalars()
        self._check_shift_points(ratios)

    def _check_maps(self) -> np.ndarray:
        """The engine map's breakpoints and torques and the gear ratios: their shapes, order
        and signs; returns the gear ratios as an array."""
        rpm = np.asarray(self.engine_rpm, float)
        trq = np.asarray(self.engine_torque_nm, float)
        ratios = np.asarray(self.gear_ratios, float)
        if rpm.ndim < 1 or trq.shape != rpm.shape or rpm.shape[-1] < 2:
            raise ValueError(
                f"Powertrain.engine_torque_nm has shape {trq.shape} but "
                f"Powertrain.engine_rpm has shape {rpm.shape}: need two equal 1-D "
                f"arrays of at least 2 breakpoints"
            )
        _check(
            "Powertrain",
            "engine_rpm",
            rpm,
            lambda a: np.all(np.diff(a, axis=-1) > 0) and np.all(a > 0),
            "positive and strictly increasing",
        )
        _check("Powertrain", "engine_torque_nm", trq, lambda a: np.all(a >= 0), ">= 0")
        batch = np.ndim(self.upshift_rpm)  # a batch of parameter sets batches every field
        for name, value in (("engine_rpm", rpm), ("gear_ratios", ratios)):
            if value.ndim not in (1, 1 + batch) or value.shape[-1] < 1:
                raise ValueError(
                    f"Powertrain.{name} has shape {value.shape}: must be 1-D (a value per "
                    "breakpoint or gear) per parameter set"
                )
        _check(
            "Powertrain",
            "gear_ratios",
            ratios,
            lambda a: np.all(a > 0) and np.all(np.diff(a, axis=-1) < 0),
            "positive and strictly decreasing (1st gear first)",
        )
        return ratios

    def _check_scalars(self):
        """Each scalar field in its range, in this table's order (the first one out of range
        is the error)."""
        positive, at_least_0 = (lambda a: np.all(a > 0)), (lambda a: a >= 0)
        for name, ok, rule in (
            ("upshift_rpm", positive, "> 0"),
            ("downshift_rpm", positive, "> 0"),
            ("rev_limit_rpm", positive, "> 0"),
            ("rev_limit_band_rpm", positive, "> 0"),
            ("idle_rpm", positive, "> 0"),
            ("wheel_radius_m", positive, "> 0"),
            ("rear_wheel_inertia_kgm2", positive, "> 0"),
            ("engine_inertia_kgm2", at_least_0, ">= 0"),
            ("mguk_power_w", at_least_0, ">= 0"),
            ("mguk_energy_per_lap_j", positive, "> 0"),
            ("mguh_recovery", lambda a: (a >= 0) & (a < 1), "in [0, 1)"),
            ("shift_time_s", at_least_0, ">= 0"),
            ("shift_ramp_s", lambda a: (a >= 0) & (a <= self.shift_time_s), "in [0, shift_time_s]"),
            ("efficiency", lambda a: (a > 0) & (a <= 1), "in (0, 1]"),
        ):
            _check("Powertrain", name, getattr(self, name), ok, rule)

    def _check_shift_points(self, ratios):
        """One parameter set's shift points: the downshift below the upshift, and no upshift
        landing below the downshift (the gearbox would hunt)."""
        if np.ndim(self.upshift_rpm) or np.ndim(self.downshift_rpm) or ratios.ndim != 1:
            return  # a batch of parameter sets: the per-set checks above still ran element-wise
        if float(self.downshift_rpm) >= float(self.upshift_rpm):
            raise ValueError(
                f"Powertrain.downshift_rpm = {self.downshift_rpm!r} must be below "
                f"Powertrain.upshift_rpm = {self.upshift_rpm!r}"
            )
        for g in range(1, ratios.size):
            after_up = float(self.upshift_rpm) * ratios[g] / ratios[g - 1]
            if after_up <= float(self.downshift_rpm):
                raise ValueError(
                    f"Powertrain.gear_ratios = {self.gear_ratios!r}: an upshift from gear {g} at "
                    f"{float(self.upshift_rpm):.0f} rpm lands at {after_up:.0f} rpm, below "
                    f"downshift_rpm = {float(self.downshift_rpm):.0f}, so the gearbox would hunt"
                )

    @property
    def num_gears(self) -> int:
        return int(np.shape(self.gear_ratios)[-1])


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Brakes:
    """Brake torque split by the bias to both axles (docs/physics.md#4-both-axles-brake).

    Full pedal commands the largest total torque at which neither axle exceeds its peak:
    ``min(peak_front / bias, peak_rear / (1 - bias))`` -- 10.3 kN m with the defaults.
    """

    peak_torque_front_nm: float = 6000.0
    peak_torque_rear_nm: float = 6000.0
    bias_front: float = 0.58

    def __post_init__(self):
        if _skip(self):
            return
        _positive("Brakes", self, "peak_torque_front_nm", "peak_torque_rear_nm")
        _check("Brakes", "bias_front", self.bias_front, lambda a: (a >= 0) & (a <= 1), "in [0, 1]")


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class Steering:
    """Front-wheel steering actuator (road-wheel angle)."""

    max_angle_rad: float = math.radians(20.0)
    max_rate_radps: float = math.radians(120.0)  # road-wheel rate limit

    def __post_init__(self):
        if _skip(self):
            return
        _check(
            "Steering",
            "max_angle_rad",
            self.max_angle_rad,
            lambda a: (a > 0) & (a < math.pi / 2),
            "in (0, pi/2)",
        )
        _positive("Steering", self, "max_rate_radps")


@_register
@dataclasses.dataclass(frozen=True, eq=False)
class VehicleParams:
    """The whole car. ``VehicleParams()`` is the default 2022-era F1 car.

    Replace a group with ``dataclasses.replace``, or use :meth:`replace` with dotted names::

        params = VehicleParams().replace(**{"brakes.bias_front": 0.62, "aero.drag_area_m2": 1.0})
    """

    chassis: Chassis = dataclasses.field(default_factory=Chassis)
    aero: Aero = dataclasses.field(default_factory=Aero)
    tyre: Tyre = dataclasses.field(default_factory=Tyre)
    powertrain: Powertrain = dataclasses.field(default_factory=Powertrain)
    brakes: Brakes = dataclasses.field(default_factory=Brakes)
    steering: Steering = dataclasses.field(default_factory=Steering)

    def __post_init__(self):
        for group, cls in _GROUPS.items():
            value = getattr(self, group)
            if not isinstance(value, cls):
                raise TypeError(
                    f"VehicleParams.{group} must be a {cls.__name__}, got {type(value).__name__}"
                )

    @classmethod
    def preset(cls, name: str) -> VehicleParams:
        """A named parameter set (:mod:`f1_env.physics.presets`, sources in
        ``docs/quali_car.md``): ``"f1_2022_quali"`` (a 2022 F1 car in qualifying trim, medium
        downforce) or ``"f1_2022_quali_low"`` (its low-downforce set-up, for Monza and Spa)."""
        from f1_env.physics.presets import PRESETS

        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}: choose one of {sorted(PRESETS)}")
        return PRESETS[name]()

    def replace(self, **changes: Any) -> VehicleParams:
        """Return a copy with ``group.field`` entries changed (validated like the constructor)."""
        groups: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            group, _, field = key.partition(".")
            if group not in _GROUPS or not field:
                raise ValueError(
                    f"unknown parameter {key!r}: use 'group.field' with group in {sorted(_GROUPS)}"
                )
            names = {f.name for f in dataclasses.fields(_GROUPS[group])}
            if field not in names:
                raise ValueError(f"unknown parameter {key!r}: {group} has {sorted(names)}")
            groups.setdefault(group, {})[field] = value
        new = {g: dataclasses.replace(getattr(self, g), **kw) for g, kw in groups.items()}
        return dataclasses.replace(self, **new)

    def astype(self, dtype) -> VehicleParams:
        """All leaves as ``jax.numpy`` arrays of ``dtype`` (e.g. float64 for checks)."""
        import jax.numpy as jnp

        return jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), self)

    def flat(self) -> dict[str, Any]:
        """``{"group.field": value}`` for every leaf field (for reports and sensitivity tables)."""
        out = {}
        for g in _GROUPS:
            for f in dataclasses.fields(_GROUPS[g]):
                out[f"{g}.{f.name}"] = getattr(getattr(self, g), f.name)
        return out


_GROUPS = {
    "chassis": Chassis,
    "aero": Aero,
    "tyre": Tyre,
    "powertrain": Powertrain,
    "brakes": Brakes,
    "steering": Steering,
}
