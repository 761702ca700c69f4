"""Named parameter sets beside the default car: :meth:`f1_env.VehicleParams.preset`.

``"f1_2022_quali"`` and ``"f1_2022_quali_low"`` are a 2022 Formula 1 car in qualifying trim, in
a medium- and a low-downforce set-up. Each value and its source (the 2022 FIA regulations,
published measurements, fitted models) or the reasoning behind it is in
``docs/quali_car.md``; the values are fixed once for every circuit.

The default car (``VehicleParams()``) is the seed's and stays the environment's default.
"""

from __future__ import annotations

import math

import numpy as np

# ---- ICE: the fuel-flow limit of the 2022 Technical Regulations (Art. 5.2.3-5.2.4) at a
# constant brake thermal efficiency: P(N) = efficiency x LHV x Q(N), Q = min(100, 0.009 N + 5.5)
FUEL_FLOW_MAX_KGPH = 100.0
FUEL_FLOW_RPM = 10_500.0  # the flow limit reaches 100 kg/h here
FUEL_LHV_JPKG = 41.6e6  # E10: 90 % fossil (~43.2 MJ/kg) + 10 % ethanol (26.8 MJ/kg)
ICE_EFFICIENCY = 0.49  # brake thermal efficiency: 566 kW at full flow
ENGINE_RPM = tuple(float(x) for x in range(4000, 15001, 500))  # the map's breakpoints

# ---- gearbox: 8 forward gears (2014+ regulations); the season's nominated ratios are not
# public: a geometric progression from 100 km/h in 1st to 350 km/h in 8th at 12 000 rpm
WHEEL_RADIUS_M = 0.36  # 18-inch Pirelli, 720 mm diameter
GEAR_SPEEDS_KPH = (100.0, 350.0)  # 1st and 8th gear at GEAR_RPM
GEAR_RPM = 12_000.0
NUM_GEARS = 8


def fuel_flow_kgph(rpm):
    """The regulations' fuel-flow limit [kg/h] at engine speed ``rpm``."""
    return np.minimum(FUEL_FLOW_MAX_KGPH, 0.009 * np.asarray(rpm, float) + 5.5)


def ice_power_w(rpm):
    """Full-throttle ICE power [W]: the fuel-flow limit burnt at ``ICE_EFFICIENCY``."""
    return ICE_EFFICIENCY * FUEL_LHV_JPKG * fuel_flow_kgph(rpm) / 3600.0


def ice_torque_nm(rpm):
    rpm = np.asarray(rpm, float)
    return ice_power_w(rpm) / (rpm * 2.0 * math.pi / 60.0)


def gear_ratios():
    """Engine-to-wheel ratios, 1st to 8th (final drive folded in)."""
    omega = GEAR_RPM * 2.0 * math.pi / 60.0
    first, top = (omega * WHEEL_RADIUS_M / (v / 3.6) for v in GEAR_SPEEDS_KPH)
    step = (first / top) ** (1.0 / (NUM_GEARS - 1))
    return first / step ** np.arange(NUM_GEARS)


def _quali(downforce_area_m2, drag_area_m2):
    # Imported here: params imports this module lazily (VehicleParams.preset).
    from f1_env.physics.params import Aero, Brakes, Chassis, Powertrain, Tyre, VehicleParams

    wheelbase = 3.60  # the 2022 maximum, which the cars ran
    front_weight = 0.458
    rpm = np.asarray(ENGINE_RPM)
    return VehicleParams(
        chassis=Chassis(
            mass_kg=798.0 + 5.0,  # minimum mass with driver + qualifying fuel
            yaw_inertia_kgm2=500.0,
            cog_to_front_m=wheelbase * (1.0 - front_weight),
            cog_to_rear_m=wheelbase * front_weight,
            cog_height_m=0.32,
        ),
        aero=Aero(
            downforce_area_m2=downforce_area_m2,
            drag_area_m2=drag_area_m2,
            balance_front=0.45,
            drs_drag_reduction=0.20,
            drs_downforce_loss=0.15,
        ),
        tyre=Tyre(mu=1.8),
        powertrain=Powertrain(
            engine_rpm=rpm,
            engine_torque_nm=ice_torque_nm(rpm),
            gear_ratios=gear_ratios(),
            upshift_rpm=11_800.0,
            downshift_rpm=9_000.0,
            rev_limit_rpm=15_000.0,
            idle_rpm=4_000.0,
            wheel_radius_m=WHEEL_RADIUS_M,
            mguk_power_w=120e3,
            mguk_energy_per_lap_j=4.0e6,
            mguh_recovery=0.10,
        ),
        brakes=Brakes(peak_torque_front_nm=13_000.0, peak_torque_rear_nm=9_000.0, bias_front=0.60),
    )


# The drag areas are the one fitted figure: the sources' 1.45 m² (medium) times 1.27, which
# brings the medium car's top speed to the two 2022 pole laps' published speed-trap speeds
# (Bahrain, COTA; docs/quali_car.md, "Top speed against the speed traps"). The low set-up has
# 0.80 of the medium's downforce and 0.75 of its drag (Harlow's Monza ratios, the same doc).
PRESETS = {
    "f1_2022_quali": lambda: _quali(downforce_area_m2=5.0, drag_area_m2=1.84),
    "f1_2022_quali_low": lambda: _quali(downforce_area_m2=4.0, drag_area_m2=1.38),
}
"""Name -> a function building the parameter set."""
