"""Named flight conditions: the world settings of :class:`~dkmpc.experiments.setup.PlantSpec` by name.

A condition name is one or more atoms joined by ``+`` (``wind6+mass+20``):

=================  ===========================================================
``calm``           nothing changed (the nominal world)
``wind<V>``        constant wind of ``V`` m/s along +x (``wind3``, ``wind6``)
``gusts[<S>]``     Dryden gusts of intensity ``S`` m/s (default 1) about the mean wind
``mass±<P>``       mass scaled by ``1 ± P/100`` (``mass+20``, ``mass-20``)
``inertia±<P>``    the three principal inertias scaled alike
``thrust±<P>``     the rotor thrust coefficient scaled
``torque±<P>``     the rotor drag-torque coefficient scaled
``tau±<P>``        the motor time constant scaled
``drag±<P>``       the parasitic and rotor drag scaled (``drag+200``: three times)
``noise[<F>]``     the ``nominal`` sensor noise (times ``F``)
``delay<K>``       actuation delay of ``K`` steps
``mdelay<K>``      measurement delay of ``K`` steps
``noaero``         RotorPy's aerodynamics off (wind then has no effect)
=================  ===========================================================

The true plant changes; the controllers keep the nominal vehicle and model.

A world file (:meth:`Condition.from_toml`) says the same in TOML, by the names of
:class:`~dkmpc.experiments.setup.PlantSpec`, for what the atoms cannot say (a wind
in any direction, other sensor noise)::

    condition = "mass+20"            # optional: a condition name, applied first
    wind_m_s = [2.0, -1.0, 0.0]      # mean wind [m/s]
    gusts_sigma_m_s = 0.5            # Dryden gust intensity [m/s]
    drag_scale = 3.0                 # any of mass_scale ... drag_scale (true over nominal)
    sensors = [0.01, 0.5, 0.02, 1.0] # "none", "nominal" or p, att, v, rates[, rotors] (m, deg, m/s, deg/s, rad/s)
    act_delay_steps = 1
    meas_delay_steps = 0
    motor_noise_std_rad_s = 0.0
    aero = true
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dkmpc.errors import ConfigError
from dkmpc.experiments.setup import PlantSpec
from dkmpc.fileio import read_input_text
from dkmpc.sim.sensors import SensorModel

#: Gust intensity of a bare ``gusts`` atom [m/s].
DEFAULT_GUSTS_M_S = 1.0
#: The parameter atoms and the PlantSpec scale each sets.
SCALE_ATOMS = {
    "mass": "mass_scale",
    "inertia": "inertia_scale",
    "thrust": "thrust_scale",
    "torque": "torque_scale",
    "tau": "motor_tau_scale",
    "drag": "drag_scale",
}
_NUM = r"\d+(?:\.\d+)?"
_ATOM = re.compile(
    rf"(?P<calm>calm)|wind(?P<wind>{_NUM})|gusts(?P<gusts>{_NUM})?|(?P<param>{'|'.join(SCALE_ATOMS)})"
    rf"(?P<sign>[+-])(?P<pct>{_NUM})|noise(?P<noise>{_NUM})?|mdelay(?P<mdelay>\d+)|delay(?P<delay>\d+)|(?P<noaero>noaero)"
)
GRAMMAR = (
    "atoms calm, wind<V>, gusts[<S>], mass|inertia|thrust|torque|tau|drag(+|-)<P>, noise[<F>], delay<K>, mdelay<K>, "
    "noaero joined by '+'"
)


@dataclass(frozen=True)
class Condition:
    """A named world: the :class:`PlantSpec` fields its atoms set.

    Attributes:
        name: the name as given (``"wind6+mass+20"``).
        changes: PlantSpec field -> value.
    """

    name: str
    changes: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def parse(cls, name: str) -> Condition:
        """Parse a condition name (module docstring).

        Raises:
            ConfigError: not a sequence of atoms joined by ``+``, or a field set twice.
        """
        text = str(name).strip()
        pos, changes = 0, {}
        while True:
            m = _ATOM.match(text, pos)
            if m is None:
                raise ConfigError(f"condition {name!r}: cannot read {text[pos:]!r}; expected {GRAMMAR}")
            for key, value in _atom_changes(m).items():
                if key in changes:
                    raise ConfigError(f"condition {name!r} sets {key} twice")
                changes[key] = value
            pos = m.end()
            if pos == len(text):
                break
            if text[pos] != "+":
                raise ConfigError(f"condition {name!r}: expected '+' between atoms at {text[pos:]!r}")
            pos += 1
        cond = cls(text, tuple(changes.items()))
        cond.apply(PlantSpec())  # a world that cannot fly (a vehicle that cannot hover) is refused here
        return cond

    @classmethod
    def from_toml(cls, path: str | Path) -> Condition:
        """A world file (module docstring): its condition, then its PlantSpec fields; named by the file.

        Raises:
            InputError: not a readable regular file.
            ConfigError: not TOML, an unknown key, or a value the world cannot take.
        """
        import tomllib

        path = Path(path)
        try:
            data = tomllib.loads(read_input_text(path, "world file"))
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not a readable TOML world file ({exc})") from None
        unknown = sorted(set(data) - set(WORLD_KEYS) - {"condition"})
        if unknown:
            raise ConfigError(f"{path}: unknown keys {unknown}; expected condition or {list(WORLD_KEYS)}")
        changes: dict[str, Any] = {}
        if "condition" in data:
            if not isinstance(data["condition"], str):
                raise ConfigError(f"{path}: condition = {data['condition']!r}; expected a condition name ({GRAMMAR})")
            try:
                changes = dict(cls.parse(data["condition"]).changes)
            except ConfigError as exc:
                raise ConfigError(f"{path}: {exc}") from None
        for key in WORLD_KEYS:
            if key in data:
                changes[key] = _world_value(path, key, data[key])
        cond = cls(str(path), tuple(changes.items()))
        try:
            cond.apply(PlantSpec())
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        return cond

    def apply(self, base: PlantSpec) -> PlantSpec:
        """``base`` with this condition's changes (wind adds to the base's)."""
        changes = dict(self.changes)
        if "wind_m_s" in changes:
            changes["wind_m_s"] = tuple(a + b for a, b in zip(base.wind_m_s, changes["wind_m_s"]))
        try:
            return dataclasses.replace(base, **changes)
        except ConfigError as exc:
            raise ConfigError(f"condition {self.name!r}: {exc}") from None

    @property
    def random(self) -> bool:
        """Whether the condition draws random numbers (gusts, sensor noise): only then do seeds differ."""
        spec = self.apply(PlantSpec())
        return spec.gusts_sigma_m_s > 0 or not spec.sensors.perfect or spec.motor_noise_std_rad_s > 0


#: The PlantSpec fields a world file may set (the vehicle is the plant's, the step the loop's).
WORLD_KEYS = (
    "aero",
    "wind_m_s",
    "gusts_sigma_m_s",
    *SCALE_ATOMS.values(),
    "sensors",
    "act_delay_steps",
    "meas_delay_steps",
    "motor_noise_std_rad_s",
)


def _world_value(path: Path, key: str, value: Any) -> Any:
    """A world file's value as PlantSpec takes it (PlantSpec checks the ranges); wrong types refused."""
    what = f"{path}: {key} = {value!r}"
    if key == "aero":
        if not isinstance(value, bool):
            raise ConfigError(f"{what}; expected true or false")
        return value
    if key == "sensors":
        if isinstance(value, str):
            return SensorModel.parse(value)
        if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return SensorModel.parse(",".join(str(v) for v in value))
        raise ConfigError(
            f"{what}; expected none, nominal or [p, att, v, rates(, rotors)] in m, deg, m/s, deg/s, rad/s"
        )
    if key == "wind_m_s":
        if not (isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)):
            raise ConfigError(f"{what}; expected [vx, vy, vz] in m/s")
        return tuple(float(v) for v in value)
    if key.endswith("_steps"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{what}; expected an integer number of steps")
        return value
    if not _is_number(value):
        raise ConfigError(f"{what}; expected a number")
    return float(value)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _atom_changes(m: re.Match) -> dict[str, Any]:
    g = m.groupdict()
    if g["calm"]:
        return {}
    if g["noaero"]:
        return {"aero": False}
    if g["wind"] is not None:
        return {"wind_m_s": (float(g["wind"]), 0.0, 0.0)}
    if m.group(0).startswith("gusts"):
        return {"gusts_sigma_m_s": float(g["gusts"]) if g["gusts"] else DEFAULT_GUSTS_M_S}
    if g["param"]:
        pct = float(g["pct"]) * (1 if g["sign"] == "+" else -1)
        if pct <= -100:
            raise ConfigError(f"{m.group(0)}: a scale of {1 + pct / 100:g}; expected above -100 %")
        return {SCALE_ATOMS[g["param"]]: 1.0 + pct / 100.0}
    if m.group(0).startswith("noise"):
        factor = float(g["noise"]) if g["noise"] else 1.0
        return {"sensors": SensorModel.preset("nominal").scaled(factor)}
    if g["mdelay"] is not None:
        return {"meas_delay_steps": int(g["mdelay"])}
    return {"act_delay_steps": int(g["delay"])}


def parse_conditions(names: str | list[str]) -> list[Condition]:
    """Comma-separated (or listed) condition names, each parsed; no repeats."""
    items = [n.strip() for n in names.split(",")] if isinstance(names, str) else [str(n).strip() for n in names]
    if not items or any(not n for n in items):
        raise ConfigError(f"conditions {names!r}: expected a comma-separated list of names ({GRAMMAR})")
    if len(set(items)) != len(items):
        raise ConfigError(f"conditions {names!r} name one more than once")
    return [Condition.parse(n) for n in items]
