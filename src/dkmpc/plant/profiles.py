"""Named vehicle profiles (:data:`VEHICLES`) and :func:`vehicle_profile`, which also reads a user's TOML file."""

from __future__ import annotations

import math
from pathlib import Path

from dkmpc.errors import ConfigError
from dkmpc.fileio import read_input_text
from dkmpc.plant.vehicle import RPM_TO_RAD_S, CommandMap, Vehicle, vehicle_differences


def _plus_frame(arm_m: float) -> tuple[tuple[float, float, float], ...]:
    """Rotor positions of a '+' frame in the order front, left, rear, right."""
    return ((arm_m, 0.0, 0.0), (0.0, arm_m, 0.0), (-arm_m, 0.0, 0.0), (0.0, -arm_m, 0.0))


#: The AscTec Pelican ('+' frame, motor order front, left, rear, right; rotors 1 and 3 spin
#: counter-clockwise seen from above). Sources: [RotorS] ethz-asl/rotors_simulator
#: ``rotors_description/urdf/pelican.xacro`` (arm 0.21 m, rotor radius 0.128 m, motor_constant
#: 9.9865e-06, moment_constant 0.016 m, time constants up 0.0125 s / down 0.025 s, max 838 rad/s,
#: rotor_drag_coefficient 8.06428e-05, body inertia 0.01/0.01/0.02 kg m^2 for 1.0 kg); [AscTec] spec
#: sheet, take-off weight up to 1.65 kg; [Dataset] WAVELab Pelican README, ``rpm = (25 + 0.875 C) * 43``;
#: [RotorPy] 3.0.0 ``hummingbird_params.py`` aerodynamic coefficients, scaled.
PELICAN = Vehicle(
    name="pelican",
    mass_kg=1.6,  # [AscTec]: the Pelican flown with its computer and sensors
    ixx_kg_m2=0.016,  # ESTIMATE: RotorS' body inertia scaled by the mass ratio 1.6
    iyy_kg_m2=0.016,
    izz_kg_m2=0.032,
    rotor_positions_m=_plus_frame(0.21),
    rotor_directions=(-1.0, 1.0, -1.0, 1.0),
    rotor_radius_m=0.128,
    k_thrust=9.9865e-06,
    k_torque=0.016 * 9.9865e-06,
    motor_tau_s=0.02,  # between RotorS' up and down constants (RotorPy takes one)
    rotor_speed_min_rad_s=1075.0 * RPM_TO_RAD_S,  # [Dataset]: command 0 (idle)
    rotor_speed_max_rad_s=838.0,
    rotor_drag_kd=8.06428e-05,
    induced_drag_kz=1.6e-04,  # ESTIMATE: twice rotor_drag_kd (Hummingbird ratio [RotorPy])
    translational_lift_kh=6.1e-03,  # ESTIMATE: Hummingbird's, scaled by the thrust-coefficient ratio
    flap_kflap=1.0e-06,  # ESTIMATE: RotorS' rolling_moment_coefficient
    drag_cdx=1.0e-02,  # ESTIMATE: twice the Hummingbird's, for about twice its frontal area
    drag_cdy=1.0e-02,
    drag_cdz=2.0e-02,
    command_map=CommandMap("AscTec 0..200", (25.0 * 43.0 * RPM_TO_RAD_S, 0.875 * 43.0 * RPM_TO_RAD_S), 0.0, 200.0),
    sources="RotorS pelican.xacro; AscTec spec sheet; WAVELab dataset README; RotorPy 3.0.0 (aero, scaled)",
)

#: Named vehicle profiles.


def _crazyflie_x_frame(arm_m: float) -> tuple[tuple[float, float, float], ...]:
    """Rotor positions of the Crazyflie's 'x' frame in the firmware's motor order M1..M4.

    M1 front right, M2 rear right, M3 rear left, M4 front left (body x forward, y left): the signs
    of the firmware's mixer (``power_distribution_quadrotor.c``, ``m1 = T - roll - pitch - yaw``,
    ``m2 = T - roll + pitch + yaw``, ``m3 = T + roll + pitch - yaw``, ``m4 = T + roll - pitch + yaw``
    with roll, pitch, yaw torques about body x, y, z) put M1, M2 at -y, M1, M4 at +x.
    """
    h = arm_m * math.sqrt(0.5)
    return ((h, -h, 0.0), (-h, -h, 0.0), (-h, h, 0.0), (h, h, 0.0))


#: The Crazyflie firmware's motor spin, M1..M4 as yaw-reaction signs: the mixer's yaw column
#: (-, +, -, +) means M1 and M3 spin counter-clockwise seen from above (reaction -z: -1), M2 and M4
#: clockwise. RotorPy's ``crazyflie_params.py`` numbers the same rotors differently (its r1 is the
#: front-left M4: r1..r4 = M4, M1, M2, M3) with the same positions and signs for each rotor.
_CRAZYFLIE_DIRECTIONS = (-1.0, 1.0, -1.0, 1.0)

#: The Crazyflie 2.1 (brushed motors), as flown in the IMRCLab logs (RPM deck, micro-SD deck), weighed
#: with battery. Sources: RotorPy 3.0.0 ``crazyflie_params.py``; the firmware's mixer for the motor order
#: and spin (:func:`_crazyflie_x_frame`); the PWM map fitted on the IMRCLab brushed logs (how, and what
#: else was measured on them: docs/VEHICLES.md).
CRAZYFLIE = Vehicle(
    name="crazyflie",
    mass_kg=0.0347,  # the logs' vehicle, weighed with battery (RotorPy: 0.03)
    ixx_kg_m2=1.43e-5,
    iyy_kg_m2=1.43e-5,
    izz_kg_m2=2.89e-5,
    rotor_positions_m=_crazyflie_x_frame(0.043),
    rotor_directions=_CRAZYFLIE_DIRECTIONS,
    rotor_radius_m=0.0225,  # ESTIMATE: 45 mm propellers (RotorPy gives none)
    k_thrust=2.3e-08,
    k_torque=7.8e-10,
    motor_tau_s=0.072,
    rotor_speed_min_rad_s=0.0,
    rotor_speed_max_rad_s=2500.0,
    rotor_drag_kd=10.2506e-07,
    induced_drag_kz=7.553e-07,
    command_map=CommandMap("PWM 0..65535", (1354.35, 0.0145574), 0.0, 65535.0),
    sources=(
        "RotorPy 3.0.0 crazyflie_params.py (mass 0.0347 kg: the IMRCLab logs' vehicle with battery); "
        "motor order and spin: bitcraze crazyflie-firmware power_distribution_quadrotor.c (M1 front right CCW, "
        "M2 rear right CW, M3 rear left CCW, M4 front left CW); rotor radius ESTIMATE (45 mm propellers); "
        "command map: a linear fit of measured rotor speed on lagged PWM, IMRCLab brushed logs jana00-jana11 "
        "(dkmpc.data.command_fit.fit_command_map; docs/VEHICLES.md)"
    ),
)

#: The Crazyflie 2.1 Brushless (with propeller guards), same frame, firmware mixer and motor order
#: as :data:`CRAZYFLIE`. Sources: [RotorPy] 3.0.0 ``rotorpy/vehicles/crazyfliebrushless_params.py``
#: (Grafe et al. 2026 "How to Model Your Crazyflie Brushless"; mass 0.044 kg, inertia, k_eta
#: 4.052e-08, k_m, k_d, k_z, k_h, tau_m 0.05 s, speeds 0..3100 rad/s; same rotor positions and
#: signs as its brushed file); [Bitcraze] 55 mm propellers. No command map: no brushless logs here.
CRAZYFLIE_BRUSHLESS = Vehicle(
    name="crazyflie-brushless",
    mass_kg=0.044,
    ixx_kg_m2=3.3e-5,
    iyy_kg_m2=3.6e-5,
    izz_kg_m2=5.9e-5,
    rotor_positions_m=_crazyflie_x_frame(0.043),
    rotor_directions=_CRAZYFLIE_DIRECTIONS,
    rotor_radius_m=0.0275,  # Bitcraze: 55 mm propellers
    k_thrust=4.052e-08,
    k_torque=7.8e-10,
    motor_tau_s=0.05,
    rotor_speed_min_rad_s=0.0,
    rotor_speed_max_rad_s=3100.0,
    rotor_drag_kd=5.09e-06,
    induced_drag_kz=1.19e-05,
    translational_lift_kh=1.11e-3,
    sources=(
        "RotorPy 3.0.0 crazyfliebrushless_params.py (Grafe et al. 2026); motor order and spin as the brushed "
        "Crazyflie (firmware power_distribution_quadrotor.c); 55 mm propellers (Bitcraze); no command map"
    ),
)

#: Named vehicle profiles.
VEHICLES: dict[str, Vehicle] = {"pelican": PELICAN, "crazyflie": CRAZYFLIE, "crazyflie-brushless": CRAZYFLIE_BRUSHLESS}


def vehicle_profile(name_or_path: str | Path | Vehicle) -> Vehicle:
    """A vehicle by profile name (:data:`VEHICLES`) or from a TOML file of :class:`Vehicle` fields.

    Raises:
        ConfigError: unknown name, unreadable file, or invalid constants.
    """
    if isinstance(name_or_path, Vehicle):
        return name_or_path
    key = str(name_or_path)
    if key in VEHICLES:
        return VEHICLES[key]
    path = Path(key)
    if path.suffix.lower() != ".toml":
        raise ConfigError(f"unknown vehicle {key!r}; expected one of {sorted(VEHICLES)} or a .toml file")
    import tomllib

    try:
        data = tomllib.loads(read_input_text(path, "vehicle file"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not a readable TOML file ({exc})") from None
    data.setdefault("name", path.stem)
    vehicle = Vehicle.from_dict(data, where=str(path))
    if vehicle.name in VEHICLES:
        diff = vehicle_differences(vehicle, VEHICLES[vehicle.name])
        if diff:
            raise ConfigError(
                f"{path}: names itself {vehicle.name!r} but is not that profile ({'; '.join(diff[:3])}); "
                "give it a name of its own"
            )
    return vehicle


# ------------------------------------------------------------ Crazyflie 2.1
