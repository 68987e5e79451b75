"""The moments a flight set identifies, against its vehicle's (known answers on synthetic rate dynamics)."""

import numpy as np
import pytest

from dkmpc.data.flight import Flight, FlightSet
from dkmpc.koopman.identifiability import moment_gains, moment_mismatch
from dkmpc.koopman.physics_rows import moment_matrix
from dkmpc.plant.profiles import PELICAN

DT = 0.01


def _flights(gain, n_flights=3, steps=1500, measured=True, seed=0):
    """Flights whose body rates obey ``d omega = dt (gain M (w - w_h) - 2 omega)`` exactly, ``M`` the Pelican's
    moments: the rotor speeds a random walk about hover (measured), or commands behind the motor lag."""
    rng = np.random.default_rng(seed)
    wh = np.full(4, PELICAN.hover_speed_rad_s)
    M = gain * moment_matrix(PELICAN, wh)
    alpha = 1.0 - np.exp(-DT / PELICAN.motor_tau_s)
    out = []
    for _ in range(n_flights):
        u = wh + np.cumsum(rng.normal(0.0, 3.0, (steps, 4)), axis=0) * 0.2 + rng.normal(0.0, 10.0, (steps, 4))
        w = np.empty_like(u)
        w[0] = u[0]
        for k in range(steps - 1):  # the motor lag (the commands' rotor speeds)
            w[k + 1] = w[k] + alpha * (u[k] - w[k])
        x = np.zeros((steps, 12))
        x[:, 2] = 1.0
        for k in range(steps - 1):
            x[k + 1, 9:12] = x[k, 9:12] + DT * (M @ (w[k] - wh) - 2.0 * x[k, 9:12])
        out.append(Flight(DT * np.arange(steps), x, u, w if measured else None, {"name": f"f{len(out)}"}))
    return FlightSet(out, {})


@pytest.mark.parametrize("measured", [True, False])
def test_moment_gains_are_the_moments_the_rates_answer_with(measured):
    for gain in (1.0, 0.2):
        g = moment_gains(_flights(gain, measured=measured), PELICAN)
        assert g is not None
        np.testing.assert_allclose(g, gain, rtol=0.03, atol=0.005)  # central differences of a first-order step


def _trimmed_flights(n_flights=4, steps=2000, seed=1):
    """Flights whose rates obey ``d omega = dt (M (w - trim_f) + D v - 2 omega)``: each flight holds its
    attitude with its own rotor trim (motors of unequal efficiency), and forward flight's aerodynamic moment
    ``D v`` is answered by rotor-speed differences ``K v`` that leave the rates alone on average."""
    rng = np.random.default_rng(seed)
    wh = np.full(4, PELICAN.hover_speed_rad_s)
    M = moment_matrix(PELICAN, wh)
    D = rng.normal(0.0, 2.0, (3, 3))
    K = -np.linalg.pinv(M) @ D  # the onboard controller's answer to the aerodynamic moment
    out = []
    for i in range(n_flights):
        trim = wh + rng.normal(0.0, 15.0, 4)
        t = DT * np.arange(steps)
        v = np.column_stack([np.sin(0.7 * t + i), np.cos(0.5 * t + 2 * i), 0.3 * np.sin(0.9 * t)])
        w = trim + v @ K.T + rng.normal(0.0, 8.0, (steps, 4))
        x = np.zeros((steps, 12))
        x[:, 2], x[:, 6:9] = 1.0, v
        for k in range(steps - 1):
            x[k + 1, 9:12] = x[k, 9:12] + DT * (M @ (w[k] - trim) + D @ v[k] - 2.0 * x[k, 9:12])
        out.append(Flight(t, x, w, w, {"name": f"f{i}"}))
    return FlightSet(out, {})


def test_moment_gains_see_past_each_flights_trim_and_the_aerodynamic_moments():
    fs = _trimmed_flights()
    np.testing.assert_allclose(moment_gains(fs, PELICAN), 1.0, rtol=0.03)
    # the negative control: one hover for all flights and no velocity, the fit the gains were first read with
    X = np.vstack([np.hstack([f.x[:-1, 9:12], f.rotor_speeds[:-1], np.ones((len(f) - 1, 1))]) for f in fs])
    Y = np.vstack([np.diff(f.x[:, 9:12], axis=0) / DT for f in fs])
    X[:, 3:7] -= np.median(X[:, 3:7], axis=0)
    coef, *_ = np.linalg.lstsq(X, Y, rcond=None)
    P = moment_matrix(PELICAN, np.full(4, PELICAN.hover_speed_rad_s))
    naive = np.einsum("ij,ij->i", coef[3:7].T, P) / np.einsum("ij,ij->i", P, P)
    assert np.all(np.abs(naive - 1.0) > 0.2)


def test_moment_mismatch_names_the_axes_that_disagree():
    assert moment_mismatch(_flights(1.0), PELICAN) == []  # the negative control: the profile's own moments
    (line,) = moment_mismatch(_flights(0.2), PELICAN, source="logs.npz")
    assert line.startswith("logs.npz: the body rates answer the rotor speeds with roll 20 %, pitch 20 %, yaw 20 %")
    assert "pelican's moments" in line
    assert moment_gains(_flights(1.0, steps=50, n_flights=2), PELICAN) is None  # too few samples to judge
    assert moment_gains(FlightSet([], {}), PELICAN) is None
    still = _flights(1.0)
    for f in still:
        f.u[:] = f.rotor_speeds[:] = PELICAN.hover_speed_rad_s  # a hover without a rotor-speed change: not judged
    assert moment_gains(still, PELICAN) is None and moment_mismatch(still, PELICAN) == []


def test_data_info_warns_of_moments_the_logs_do_not_identify(tmp_path, capsys):
    from dkmpc.cli import main

    fs = _flights(0.2)
    fs.meta["vehicle"] = PELICAN.to_dict()
    path = fs.save(tmp_path / "weak.npz")
    assert main(["data", "info", str(path)]) == 0
    assert "roll 20 %, pitch 20 %, yaw 20 % of pelican's moments" in capsys.readouterr().err
    good = _flights(1.0)
    good.meta["vehicle"] = PELICAN.to_dict()
    assert main(["data", "info", str(good.save(tmp_path / "good.npz"))]) == 0
    assert "moments" not in capsys.readouterr().err


@pytest.mark.parametrize("rotor_states", [True, False])
def test_a_models_moments_are_read_one_step_from_hover(rotor_states):
    import dataclasses

    from dkmpc.koopman.identifiability import model_moment_gains, model_moment_mismatch
    from dkmpc.koopman.linearized import linearized_koopman

    physics = linearized_koopman(PELICAN, rotor_states=rotor_states)  # the vehicle's own linearisation
    np.testing.assert_allclose(model_moment_gains(physics), 1.0, atol=1e-3)
    assert model_moment_mismatch(physics) == []  # the negative control
    A, B = physics.A.copy(), physics.B.copy()
    if rotor_states:  # the rate rows' rotor-state columns (latent = scaled state first)
        A[9:12, 12:16] *= 0.2
    else:
        B[9:12] *= 0.2
    weak = dataclasses.replace(physics, A=A, B=B)
    np.testing.assert_allclose(model_moment_gains(weak), 0.2, atol=1e-3)
    (line,) = model_moment_mismatch(weak, "m.dkm")
    assert line.startswith("m.dkm: the model answers a rotor-speed difference with roll 20 %, pitch 20 %, yaw 20 %")
    if rotor_states:
        A2 = physics.A.copy()
        A2[9:12, 12:16] *= -1.0
        flipped = dataclasses.replace(physics, A=A2)
        np.testing.assert_allclose(model_moment_gains(flipped), -1.0, atol=1e-3)  # the wrong sign
        assert model_moment_mismatch(flipped)
    assert model_moment_gains(dataclasses.replace(physics, vehicle=None)) is None


def _vertical_flights(command_scale=1.0, n_flights=3, steps=1500, seed=2):
    """Flights whose climb obeys the hover linearisation's thrust exactly, ``dvz = dt g (mean(w^2) / w_h^2 - 1)``,
    with ``w`` the commands behind the motor lag; the logged commands' deviation from hover is ``command_scale``
    times the true one (a command map that is off), the measured rotor speeds the true ones."""
    from dkmpc.koopman.rotors import lagged_commands

    rng = np.random.default_rng(seed)
    wh = PELICAN.hover_speed_rad_s
    out = []
    for i in range(n_flights):
        u = wh + np.cumsum(rng.normal(0.0, 2.0, (steps, 4)), axis=0) * 0.1 + rng.normal(0.0, 8.0, (steps, 4))
        w = lagged_commands(u, DT, PELICAN.motor_tau_s)
        x = np.zeros((steps, 12))
        x[:, 2] = 1.0
        for k in range(steps - 1):
            x[k + 1, 8] = x[k, 8] + DT * PELICAN.g_m_s2 * (np.mean(w[k] ** 2) / wh**2 - 1.0)
        logged = wh + command_scale * (u - wh)
        out.append(Flight(DT * np.arange(steps), x, logged, w, {"name": f"v{i}"}))
    return FlightSet(out, {})


def test_the_collective_gain_reads_the_climb_per_thrust_and_says_when_the_commands_miss_it():
    from dkmpc.koopman.identifiability import collective_gain, collective_mismatch

    good = _vertical_flights()
    assert collective_gain(good, PELICAN, measured=True) == pytest.approx(1.0, rel=0.03)
    assert collective_gain(good, PELICAN, measured=False) == pytest.approx(1.0, rel=0.03)
    assert collective_mismatch(good, PELICAN) == []  # the negative control
    off = _vertical_flights(command_scale=5.0)  # the commands swing five times what the rotors do
    assert collective_gain(off, PELICAN, measured=False) == pytest.approx(0.2, rel=0.05)
    assert collective_gain(off, PELICAN, measured=True) == pytest.approx(1.0, rel=0.03)
    (line,) = collective_mismatch(off, PELICAN, source="logs.npz")
    assert line.startswith("logs.npz: the vertical acceleration answers the commands") and "20 %" in line
    assert "measured rotor speeds: 100 %" in line and "rotor_source=measured" in line
    assert collective_gain(FlightSet([], {}), PELICAN, measured=False) is None


def test_data_info_says_what_the_logs_identify_of_the_input_paths(tmp_path, capsys):
    import json

    from dkmpc.cli import main

    fs = _flights(0.2)
    fs.meta["vehicle"] = PELICAN.to_dict()
    path = fs.save(tmp_path / "weak.npz")
    assert main(["data", "info", str(path), "--json"]) == 0
    paths = json.loads(capsys.readouterr().out)["input_paths"]
    assert paths["vehicle"] == "pelican"
    np.testing.assert_allclose(paths["moments"], 0.2, rtol=0.03, atol=0.005)
    assert main(["data", "info", str(path)]) == 0
    assert "input paths  moments roll 20 %, pitch 20 %, yaw 20 % of pelican's" in capsys.readouterr().out
    bare = _flights(1.0)  # no vehicle named: nothing judged
    assert main(["data", "info", str(bare.save(tmp_path / "bare.npz")), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["input_paths"] is None
