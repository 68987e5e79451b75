"""What a flight set says of its vehicle's input paths: the moments and the collective thrust, against the profile's.

A model learned from logs takes its input paths from them, and a controller inverts those paths. Logs can
fail to carry them: an onboard controller that makes the rotor-speed differences follow the rate errors
(a fit then learns part of its reaction), rotor speeds that lag or differ from the true ones, a vehicle
unlike its profile. A model that inherits a moment a few times too small commands a few times the
differential thrust a vehicle with the profile's moments needs, and the vehicle flips
(docs/REAL_FLIGHTS.md, "Flying it"). :func:`moment_gains` measures it before any training: a
least-squares fit of the body rates' one-step change over ``dt`` (what a model's rate rows learn) on the
body rates, the rotor speeds, the velocity in the heading frame (the aerodynamic moments of forward
flight, which the onboard controller answers with rotor-speed differences that turn nothing) and one
constant per flight (its trim: motors of unequal efficiency hold the attitude with unequal speeds, a
different trim per battery or payload; the moments are read off each flight's own variation); each axis'
fitted row projected on the profile's moment row at the data's hover
(:func:`~dkmpc.koopman.physics_rows.moment_matrix`). Without the trims and the velocity the Crazyflie
logs' moments came out at a fifth (brushed) and half (payload) of what they give with them
(docs/REAL_FLIGHTS.md). Outside :data:`GAIN_RANGE`
:func:`moment_mismatch` says so. :func:`collective_gain` reads the climb's answer to the collective thrust the
same way, from the measured rotor speeds or from the commands a model trains on (:func:`collective_mismatch`:
where the commands, through the vehicle's command map, miss it). :func:`model_moment_gains` asks the moments of
a trained model, one predicted step from hover: what DK-MPC will invert (`dkmpc model info` prints it, the
tasks warn before flying).
"""

from __future__ import annotations

import numpy as np

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.koopman.numpy_model import NumpyKoopman
from dkmpc.koopman.physics_rows import moment_matrix
from dkmpc.koopman.rotors import lagged_commands
from dkmpc.plant.vehicle import Vehicle

#: The gains (the logs' moment over the profile's, per axis) within which the logs agree with the profile.
GAIN_RANGE = (0.5, 2.0)
#: Fewer samples than this are not judged.
MIN_SAMPLES = 200
AXES = ("roll", "pitch", "yaw")


def _speeds(f: Flight, vehicle: Vehicle, measured: bool) -> np.ndarray:
    """A flight's rotor speeds: the measured ones, or its commands through ``vehicle``'s motor lag."""
    if measured and f.rotor_speeds is not None:
        return f.rotor_speeds
    return lagged_commands(f.u, f.dt_s, vehicle.motor_tau_s)


def _heading_velocity(x: np.ndarray) -> np.ndarray:
    """``(T, 3)`` the velocity of states ``x (T, 12)`` in their heading frame."""
    cy, sy = np.cos(x[:, 5]), np.sin(x[:, 5])
    return np.column_stack([cy * x[:, 6] + sy * x[:, 7], cy * x[:, 7] - sy * x[:, 6], x[:, 8]])


def _per_flight_fit(rows: list[np.ndarray], targets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """``(coefficients of the rows' columns, the finite samples' regressors)`` of a least-squares fit of
    ``targets`` on ``rows`` and one constant per flight (each flight's trim: the fit reads its coefficients
    off each flight's own variation); ``None`` for fewer than :data:`MIN_SAMPLES` finite samples."""
    if not rows:
        return None
    own = np.zeros((sum(r.shape[0] for r in rows), len(rows)))
    at = np.cumsum([0] + [r.shape[0] for r in rows])
    for i in range(len(rows)):
        own[at[i] : at[i + 1], i] = 1.0
    X, Y = np.hstack([np.vstack(rows), own]), np.vstack(targets)
    ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Y), axis=1)
    X, Y = X[ok], Y[ok]
    if X.shape[0] < MIN_SAMPLES or np.all(np.std(Y, axis=0) == 0):
        return None
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    return coef[: rows[0].shape[1]], X[:, : rows[0].shape[1]]


def moment_gains(fs: FlightSet, vehicle: Vehicle) -> np.ndarray | None:
    """``(3,)`` the logs' roll, pitch and yaw moment per rotor-speed difference over ``vehicle``'s (module
    docstring: their trims and the velocity's aerodynamic moments apart), or ``None`` for fewer than
    :data:`MIN_SAMPLES` samples, inputs that are not rotor speeds, a rotor speed that never changes or body
    rates that never do.
    The rotor speeds are the measured ones where every flight has them, else the commands through the
    vehicle's motor lag."""
    if not len(fs) or str(fs.meta.get("input_unit", "")).startswith("normalised"):
        return None
    measured = all(f.rotor_speeds is not None for f in fs)
    rows, targets, speeds = [], [], []
    for f in fs:
        w = _speeds(f, vehicle, measured)
        if len(f) < 4 or np.sum(np.all(np.isfinite(w), axis=1)) < 2:
            continue
        x = f.x[:-1]
        rows.append(np.hstack([x[:, 9:12], w[:-1], _heading_velocity(x)]))
        targets.append(np.diff(f.x[:, 9:12], axis=0) / f.dt_s)
        speeds.append(w[np.all(np.isfinite(w), axis=1)])
    if not speeds:
        return None
    hover = np.median(np.vstack(speeds), axis=0)
    for r in rows:
        r[:, 3:7] -= hover
    fit = _per_flight_fit(rows, targets)
    if fit is None or not np.all(hover > 0) or np.any(np.std(fit[1][:, 3:7], axis=0) < 1e-6 * hover):
        return None  # rotor speeds or body rates that never change: not a flight to judge the moments on
    return _per_axis(fit[0][3:7].T, moment_matrix(vehicle, hover))


def collective_gain(fs: FlightSet, vehicle: Vehicle, measured: bool) -> float | None:
    """The logs' vertical acceleration per collective thrust over the hover linearisation's: a least-squares
    fit of ``vz``'s one-step change on ``mean(w^2) cos(roll) cos(pitch)``, the heading-frame velocity and one
    constant per flight, over ``g / mean(w_h^2)`` (``w_h`` the rotor speeds' median, where they carry the
    weight). ``measured``: the measured rotor speeds (``None`` where a flight has none), else the commands
    through ``vehicle``'s motor lag, as a model trains on them. ``None`` for too few samples or normalised
    inputs."""
    if not len(fs) or str(fs.meta.get("input_unit", "")).startswith("normalised"):
        return None
    if measured and not all(f.rotor_speeds is not None for f in fs):
        return None
    rows, targets, speeds = [], [], []
    for f in fs:
        w = _speeds(f, vehicle, measured)
        if len(f) < 4:
            continue
        x = f.x[:-1]
        thrust = np.mean(w[:-1] ** 2, axis=1) * np.cos(x[:, 3]) * np.cos(x[:, 4])
        rows.append(np.column_stack([thrust, _heading_velocity(x)]))
        targets.append(np.diff(f.x[:, 8])[:, None] / f.dt_s)
        speeds.append(w[np.all(np.isfinite(w), axis=1)])
    fit = _per_flight_fit(rows, targets)
    if fit is None or not speeds or np.std(fit[1][:, 0]) == 0:
        return None
    w2_hover = float(np.mean(np.median(np.vstack(speeds), axis=0) ** 2))
    return float(fit[0][0, 0] / (vehicle.g_m_s2 / w2_hover))


def _per_axis(fitted: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """``(3,)`` each row of the ``(3, 4)`` ``fitted`` moments projected on the same row of ``profile``'s."""
    return np.einsum("ij,ij->i", fitted, profile) / np.einsum("ij,ij->i", profile, profile)


def gains_text(gains) -> str:
    """``"roll 16 %, pitch 2 %, yaw 10 %"``: moment gains (roll, pitch, yaw) as the warnings and ``data info``
    say them."""
    return ", ".join(f"{a} {100 * g:.0f} %" for a, g in zip(AXES, gains))


def _outside(gains: np.ndarray | None) -> str | None:
    """:func:`gains_text` where an axis of ``gains`` lies outside :data:`GAIN_RANGE`, else ``None`` (also for no
    gains)."""
    lo, hi = GAIN_RANGE
    if gains is None or np.all((gains >= lo) & (gains <= hi)):
        return None
    return gains_text(gains)


def moment_mismatch(fs: FlightSet, vehicle: Vehicle, source: str | None = None) -> list[str]:
    """One line where :func:`moment_gains` lies outside :data:`GAIN_RANGE` on an axis, else none."""
    return moment_warning(moment_gains(fs, vehicle), vehicle.name, source)


def moment_warning(gains: np.ndarray | None, vehicle_name: str, source: str | None = None) -> list[str]:
    """:func:`moment_mismatch`'s line for the logs' gains already computed (``None``: none)."""
    said = _outside(gains)
    if said is None:
        return []
    lo, hi = GAIN_RANGE
    where = f"{source}: " if source else ""
    return [
        f"{where}the body rates answer the rotor speeds with {said} of {vehicle_name}'s moments (a least-squares "
        f"fit of the angular accelerations; {lo:g}-{hi:g}x agrees): feedback in the logs hides the moments, or "
        "the vehicle's geometry, inertia or command map differ; a model learned from them may command the wrong "
        f"differential thrust on a vehicle with {vehicle_name}'s moments (docs/REAL_FLIGHTS.md, 'Flying it')"
    ]


def collective_mismatch(fs: FlightSet, vehicle: Vehicle, source: str | None = None) -> list[str]:
    """One line where :func:`collective_gain` of the commands (what a model trains on by default) lies outside
    :data:`GAIN_RANGE`, with the measured rotor speeds' beside it where the logs have them; else none."""
    cmd = collective_gain(fs, vehicle, measured=False)
    lo, hi = GAIN_RANGE
    if cmd is None or lo <= cmd <= hi:
        return []
    return collective_warning(cmd, collective_gain(fs, vehicle, measured=True), vehicle.name, source)


def collective_warning(
    commands: float | None, measured: float | None, vehicle_name: str, source: str | None = None
) -> list[str]:
    """:func:`collective_mismatch`'s line for the gains already computed: of the ``commands`` and the
    ``measured`` rotor speeds (``None``: not judged)."""
    lo, hi = GAIN_RANGE
    if commands is None or lo <= commands <= hi:
        return []
    where = f"{source}: " if source else ""
    seen = "" if measured is None else f" (the measured rotor speeds: {100 * measured:.0f} %)"
    hint = " `--set rotor_source=measured` trains on those." if measured is not None and lo <= measured <= hi else ""
    return [
        f"{where}the vertical acceleration answers the commands (through {vehicle_name}'s command map and motor "
        f"lag) with {100 * commands:.0f} % of the collective thrust of the hover linearisation{seen}; "
        f"{lo:g}-{hi:g}x agrees: a model trained on the commands learns that collective, and DK-MPC inverts it.{hint}"
    ]


def model_moment_gains(model: NumpyKoopman) -> np.ndarray | None:
    """``(3,)`` the model's own roll, pitch and yaw moment per rotor-speed difference over its vehicle's: one
    predicted step from hover at the origin with one rotor 1 % faster (its input, and a rotor-state model's
    rotor state too: a rotor held at that speed), projected per axis as :func:`moment_gains` projects the
    logs'. ``None`` for a model without vehicle facts or without the quadrotor's state."""
    vf = model.vehicle
    names = tuple(model.state_names)
    if vf is None or names[9:12] != ("p", "q", "r"):
        return None
    hover = np.asarray(vf.hover_input_rad_s, dtype=float)
    s0 = np.zeros(model.state_dim)
    if model.rotor_states:
        s0[12:16] = hover
    u = hover[None, None, :]
    base = model.rollout(s0[None], u)[0, 1, 9:12]
    cols = []
    for j in range(4):
        s, uj, dw = s0.copy(), u.copy(), 0.01 * hover[j]
        uj[0, 0, j] += dw
        if model.rotor_states:
            s[12 + j] += dw  # a rotor already at the faster speed, and held there
        cols.append((model.rollout(s[None], uj)[0, 1, 9:12] - base) / (model.dt_s * dw))
    return _per_axis(np.array(cols).T, moment_matrix(vf.vehicle, hover))


def model_moment_mismatch(model: NumpyKoopman, source: str | None = None) -> list[str]:
    """One line where :func:`model_moment_gains` lies outside :data:`GAIN_RANGE` on an axis, else none."""
    name = model.vehicle.vehicle.name if model.vehicle is not None else "its vehicle"
    return model_moment_warning(model_moment_gains(model), name, source)


def model_moment_warning(gains: np.ndarray | None, vehicle_name: str, source: str | None = None) -> list[str]:
    """:func:`model_moment_mismatch`'s line for gains already computed (``None``: none)."""
    said = _outside(gains)
    if said is None:
        return []
    lo, hi = GAIN_RANGE
    where = f"{source}: " if source else ""
    return [
        f"{where}the model answers a rotor-speed difference with {said} of {vehicle_name}'s moments (one step from "
        f"hover; {lo:g}-{hi:g}x agrees): DK-MPC inverts that, and a vehicle with {vehicle_name}'s moments may flip "
        "(were its logs flown under feedback that hides the moments? `dkmpc data info` says so)"
    ]
