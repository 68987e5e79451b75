"""A vehicle: the physical constants every part of dkmpc flies by.

One :class:`Vehicle` describes a quadrotor: mass and inertia, where its four
rotors sit and which way they spin, the rotor thrust and torque coefficients,
the motor time constant, the rotor-speed bounds, RotorPy's aerodynamic
coefficients and, for logs that hold only motor commands, the map from command
units to rotor speed (:class:`CommandMap`). The plant, the nominal model, the
NMPC and SE3 baselines, DK-MPC's input bounds, the simulator, the flight files
and the model files all carry one (see :func:`dkmpc.plant.profiles.vehicle_profile` for the named
profiles).

Conventions (those of :mod:`dkmpc.state`): body frame x forward, y left, z up;
rotor positions in the body frame in the vehicle's motor order;
``rotor_directions`` is RotorPy's sign of each rotor's yaw reaction on the body
(a rotor spinning counter-clockwise seen from above is driven by a +z motor
torque, so its reaction on the body is -z: direction -1). With these signs a
positive yaw-moment command (:meth:`Vehicle.allocation_matrix` row 3) raises
yaw in both the nominal model and RotorPy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dkmpc.errors import ConfigError
from dkmpc.state import NU

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class CommandMap:
    """Motor command units to rotor speed: ``w [rad/s] = sum_i coeffs[i] c^i`` on ``[lo, hi]``.

    Attributes:
        unit: what a command is (e.g. ``"AscTec 0..200"``, ``"PWM 0..65535"``).
        coeffs: polynomial coefficients, constant first [rad/s per unit^i].
        lo, hi: the command range.
    """

    unit: str
    coeffs: tuple[float, ...]
    lo: float
    hi: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "coeffs", tuple(float(c) for c in self.coeffs))
        if not self.coeffs or not all(math.isfinite(c) for c in self.coeffs):
            raise ConfigError(f"CommandMap coeffs = {self.coeffs!r}; expected finite numbers")
        if not (math.isfinite(self.lo) and math.isfinite(self.hi) and self.lo < self.hi):
            raise ConfigError(f"CommandMap range [{self.lo}, {self.hi}]; expected finite lo < hi")
        w = self.to_speed(np.linspace(self.lo, self.hi, 65))
        if not np.all(np.diff(w) > 0):
            raise ConfigError(f"CommandMap {self.coeffs} is not increasing on [{self.lo}, {self.hi}]")

    def to_speed(self, c: np.ndarray | float) -> np.ndarray:
        """Commands (any shape) -> rotor speeds [rad/s] (the polynomial, not clipped)."""
        c = np.asarray(c, dtype=float)
        return np.polynomial.polynomial.polyval(c, self.coeffs)

    def from_speed(self, w: np.ndarray | float) -> np.ndarray:
        """Rotor speeds [rad/s] -> commands (the inverse on ``[lo, hi]``, by bisection for non-linear maps)."""
        w = np.asarray(w, dtype=float)
        coeffs = list(self.coeffs)
        if len(coeffs) <= 2:
            gain = coeffs[1] if len(coeffs) == 2 else 0.0
            if gain == 0.0:
                raise ConfigError("a constant CommandMap has no inverse")
            return (w - coeffs[0]) / gain
        lo, hi = np.full(w.shape, self.lo), np.full(w.shape, self.hi)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = self.to_speed(mid) < w
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return 0.5 * (lo + hi)

    def to_dict(self) -> dict[str, Any]:
        return {"unit": self.unit, "coeffs": list(self.coeffs), "lo": self.lo, "hi": self.hi}


#: The largest condition number of the (normalised) allocation matrix a vehicle may have: beyond it two
#: rotors sit (almost) in one place or all in a line, and no controller can set the four moments.
MAX_ALLOCATION_COND = 1e6
#: The relative tolerance within which two vehicles' facts count as the same (:func:`vehicle_differences`).
FACTS_RTOL = 0.01
#: The facts compared by :func:`vehicle_differences`.
COMPARED_FACTS = ("mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "k_thrust", "k_torque", "motor_tau_s",
                  "rotor_speed_min_rad_s", "rotor_speed_max_rad_s")  # fmt: skip


def vehicle_differences(a: Vehicle, b: Vehicle, rtol: float = FACTS_RTOL) -> list[str]:
    """The facts in which ``a`` and ``b`` differ by more than ``rtol`` (names are not facts).

    Compared: :data:`COMPARED_FACTS`, the rotor positions (to ``rtol`` of the larger arm) and the rotor
    directions. Returns lines like ``"mass_kg 0.5 vs 1.0"``; empty when they are the same vehicle.
    """
    out = []
    for name in COMPARED_FACTS:
        va, vb = float(getattr(a, name)), float(getattr(b, name))
        if abs(va - vb) > rtol * max(abs(va), abs(vb)):
            out.append(f"{name} {va:.6g} vs {vb:.6g}")
    arm = max(a.arm_length_m, b.arm_length_m)
    if np.max(np.abs(a.rotor_positions - b.rotor_positions)) > rtol * arm:
        out.append(f"rotor_positions_m {a.rotor_positions_m} vs {b.rotor_positions_m}")
    if a.rotor_directions != b.rotor_directions:
        out.append(f"rotor_directions {a.rotor_directions} vs {b.rotor_directions}")
    return out


@dataclass(frozen=True)
class Vehicle:
    """A quadrotor's physical constants (SI units).

    Attributes:
        name: the profile's name (``"pelican"``, ...).
        mass_kg: total mass.
        ixx_kg_m2, iyy_kg_m2, izz_kg_m2: principal inertia.
        rotor_positions_m: four ``(x, y, z)`` rotor hub positions in the body frame [m], motor order.
        rotor_directions: four yaw-reaction signs (module docstring).
        rotor_radius_m: propeller radius [m].
        k_thrust: thrust per squared rotor speed [N/(rad/s)^2].
        k_torque: yaw drag torque per squared rotor speed [N m/(rad/s)^2].
        motor_tau_s: first-order motor time constant [s].
        rotor_speed_min_rad_s, rotor_speed_max_rad_s: rotor-speed bounds [rad/s].
        rotor_drag_kd: rotor drag (H-force) coefficient [N/((rad/s)(m/s))].
        induced_drag_kz: induced inflow coefficient [N/((rad/s)(m/s))].
        translational_lift_kh: translational lift per rotor [N/(m/s)^2].
        flap_kflap: blade-flapping moment coefficient [N m/((rad/s)(m/s))].
        drag_cdx, drag_cdy, drag_cdz: parasitic frame drag [N/(m/s)^2].
        g_m_s2: gravity (9.81, the value RotorPy hard-codes).
        command_map: motor command units to rotor speed, for logs without rotor speeds.
        sources: where the numbers come from (free text, kept with the profile).
    """

    name: str
    mass_kg: float
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    rotor_positions_m: tuple[tuple[float, float, float], ...]
    rotor_directions: tuple[float, ...]
    rotor_radius_m: float
    k_thrust: float
    k_torque: float
    motor_tau_s: float
    rotor_speed_min_rad_s: float
    rotor_speed_max_rad_s: float
    rotor_drag_kd: float = 0.0
    induced_drag_kz: float = 0.0
    translational_lift_kh: float = 0.0
    flap_kflap: float = 0.0
    drag_cdx: float = 0.0
    drag_cdy: float = 0.0
    drag_cdz: float = 0.0
    g_m_s2: float = 9.81
    command_map: CommandMap | None = None
    sources: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        pos = tuple(tuple(float(v) for v in p) for p in self.rotor_positions_m)
        if len(pos) != NU or any(len(p) != 3 for p in pos):
            raise ConfigError(f"Vehicle {self.name!r}: rotor_positions_m needs {NU} (x, y, z) positions; found {pos}")
        object.__setattr__(self, "rotor_positions_m", pos)
        dirs = tuple(float(d) for d in self.rotor_directions)
        if len(dirs) != NU or any(d not in (-1.0, 1.0) for d in dirs) or sum(dirs) != 0.0:
            raise ConfigError(
                f"Vehicle {self.name!r}: rotor_directions = {self.rotor_directions!r}; expected {NU} signs +-1, "
                "two of each (a quadrotor needs its yaw reactions to cancel)"
            )
        object.__setattr__(self, "rotor_directions", dirs)
        if isinstance(self.command_map, dict):
            object.__setattr__(self, "command_map", CommandMap(**self.command_map))
        positive = ("mass_kg", "ixx_kg_m2", "iyy_kg_m2", "izz_kg_m2", "rotor_radius_m", "k_thrust", "k_torque",
                    "rotor_speed_max_rad_s", "motor_tau_s", "g_m_s2")  # fmt: skip
        nonneg = ("rotor_speed_min_rad_s", "rotor_drag_kd", "induced_drag_kz", "translational_lift_kh",
                  "flap_kflap", "drag_cdx", "drag_cdy", "drag_cdz")  # fmt: skip
        for name in positive + nonneg:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise ConfigError(f"Vehicle {self.name!r}: {name} = {v!r}; expected a finite number")
            if (name in positive and v <= 0) or v < 0:
                bound = "> 0" if name in positive else ">= 0"
                raise ConfigError(f"Vehicle {self.name!r}: {name} = {v}; expected {bound}")
        if self.rotor_speed_min_rad_s >= self.rotor_speed_max_rad_s:
            raise ConfigError(
                f"Vehicle {self.name!r}: rotor speed range [{self.rotor_speed_min_rad_s}, "
                f"{self.rotor_speed_max_rad_s}] rad/s is empty; expected min < max"
            )
        g = self.allocation_matrix() / np.array([[self.k_thrust], [self.k_thrust], [self.k_thrust], [self.k_torque]])
        if np.linalg.cond(g) > MAX_ALLOCATION_COND:
            raise ConfigError(
                f"Vehicle {self.name!r}: its rotors cannot set thrust, roll, pitch and yaw independently "
                f"(rotor_positions_m {self.rotor_positions_m}: co-located or in a line); expected four rotors "
                "around the centre"
            )
        if self.hover_speed_rad_s >= self.rotor_speed_max_rad_s:
            raise ConfigError(
                f"Vehicle {self.name!r}: hover needs {self.hover_speed_rad_s:.1f} rad/s per rotor but the maximum "
                f"is {self.rotor_speed_max_rad_s} rad/s; expected a vehicle that can hover"
            )

    # ------------------------------------------------------------ derived facts
    @property
    def inertia_kg_m2(self) -> np.ndarray:
        """``(3, 3)`` diagonal inertia matrix [kg m^2]."""
        return np.diag([self.ixx_kg_m2, self.iyy_kg_m2, self.izz_kg_m2])

    @property
    def rotor_positions(self) -> np.ndarray:
        """``(4, 3)`` rotor hub positions in the body frame [m], motor order."""
        return np.array(self.rotor_positions_m, dtype=float)

    @property
    def arm_length_m(self) -> float:
        """Largest horizontal distance of a rotor hub from the centre [m] (the vehicle's size)."""
        return float(np.max(np.linalg.norm(self.rotor_positions[:, :2], axis=1)))

    @property
    def radius_m(self) -> float:
        """Radius of a sphere around the vehicle, propellers included [m]."""
        return self.arm_length_m + self.rotor_radius_m

    @property
    def frame(self) -> str:
        """``"+"`` when the rotors sit on the body axes, ``"x"`` when between them, else ``"other"``."""
        ang = np.degrees(np.arctan2(self.rotor_positions[:, 1], self.rotor_positions[:, 0])) % 90.0
        if np.allclose(np.minimum(ang, 90.0 - ang), 0.0, atol=1.0):
            return "+"
        if np.allclose(ang, 45.0, atol=1.0):
            return "x"
        return "other"

    @property
    def u_min(self) -> np.ndarray:
        """``(4,)`` lower rotor-speed bound [rad/s]."""
        return np.full(NU, self.rotor_speed_min_rad_s)

    @property
    def u_max(self) -> np.ndarray:
        """``(4,)`` upper rotor-speed bound [rad/s]."""
        return np.full(NU, self.rotor_speed_max_rad_s)

    @property
    def hover_speed_rad_s(self) -> float:
        """Rotor speed at which four equal rotors carry the weight [rad/s]."""
        return math.sqrt(self.mass_kg * self.g_m_s2 / (NU * self.k_thrust))

    @property
    def hover_input(self) -> np.ndarray:
        """``(4,)`` hover command [rad/s]."""
        return np.full(NU, self.hover_speed_rad_s)

    @property
    def thrust_to_weight(self) -> float:
        """Largest collective thrust over weight (all rotors at the maximum speed)."""
        return NU * self.k_thrust * self.rotor_speed_max_rad_s**2 / (self.mass_kg * self.g_m_s2)

    def allocation_matrix(self) -> np.ndarray:
        """Map squared rotor speeds to collective thrust and body moments.

        Returns:
            ``(4, 4)`` matrix ``G`` with ``[T, Mx, My, Mz] = G @ (u**2)``:
            T [N] along body z, moments [N m] about body x, y, z.
        """
        kt, km = self.k_thrust, self.k_torque
        pos = self.rotor_positions
        g = np.empty((4, NU))
        g[0] = kt
        g[1] = kt * pos[:, 1]  # Mx = sum y_i T_i
        g[2] = -kt * pos[:, 0]  # My = -sum x_i T_i
        g[3] = km * np.asarray(self.rotor_directions)
        return g

    def to_rotorpy_dict(self) -> dict[str, Any]:
        """The parameter dictionary RotorPy's ``Multirotor`` and ``SE3Control`` read."""
        pos = self.rotor_positions
        return {
            "mass": self.mass_kg,
            "Ixx": self.ixx_kg_m2,
            "Iyy": self.iyy_kg_m2,
            "Izz": self.izz_kg_m2,
            "Ixy": 0.0,
            "Iyz": 0.0,
            "Ixz": 0.0,
            "num_rotors": NU,
            "rotor_radius": self.rotor_radius_m,
            "rotor_pos": {f"r{i + 1}": pos[i].copy() for i in range(NU)},
            "rotor_directions": np.asarray(self.rotor_directions, dtype=float),
            "rI": np.zeros(3),
            "c_Dx": self.drag_cdx,
            "c_Dy": self.drag_cdy,
            "c_Dz": self.drag_cdz,
            "k_eta": self.k_thrust,
            "k_m": self.k_torque,
            "k_d": self.rotor_drag_kd,
            "k_z": self.induced_drag_kz,
            "k_h": self.translational_lift_kh,
            "k_flap": self.flap_kflap,
            "tau_m": self.motor_tau_s,
            "rotor_speed_min": self.rotor_speed_min_rad_s,
            "rotor_speed_max": self.rotor_speed_max_rad_s,
            "motor_noise_std": 0.0,
        }

    # ------------------------------------------------------------- (de)serialise
    def replace(self, **changes: Any) -> Vehicle:
        """A copy with ``changes`` applied (validated)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able description; :meth:`from_dict` restores it exactly."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["rotor_positions_m"] = [list(p) for p in self.rotor_positions_m]
        d["rotor_directions"] = list(self.rotor_directions)
        d["command_map"] = None if self.command_map is None else self.command_map.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, where: str = "vehicle") -> Vehicle:
        """Build from a mapping (a data or model file, a TOML file); unknown or missing keys are a ConfigError."""
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a vehicle must be a table of constants; found {type(d).__name__}")
        fields_ = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(fields_))
        if unknown:
            raise ConfigError(f"{where}: unknown vehicle keys {unknown}; expected some of {sorted(fields_)}")
        required = [n for n, f in fields_.items() if f.default is dataclasses.MISSING]
        missing = sorted(set(required) - set(d))
        if missing:
            raise ConfigError(f"{where}: the vehicle lacks {missing}")
        kw = dict(d)
        cm = kw.get("command_map")
        try:
            if isinstance(cm, dict):
                kw["command_map"] = CommandMap(**cm)
            for k, v in kw.items():
                if k not in ("name", "sources", "command_map", "rotor_positions_m", "rotor_directions"):
                    kw[k] = float(v)
            return cls(**kw)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: invalid vehicle ({exc})") from None
