"""Prediction baselines for :mod:`dkmpc.koopman.prediction`: DMDc, EDMD with control, nominal physics.

Every predictor has ``name``, ``rotor_states`` (whether it takes the 16-state
with measured rotor speeds) and ``rollout(s0 (N, ds), u (N, L, 4)) -> (N, L+1,
ds)`` in physical units, like :class:`~dkmpc.koopman.model.DeepKoopman` and
:class:`~dkmpc.koopman.numpy_model.NumpyKoopman`.

* :class:`DMDc`: ``s_sc[k+1] = A s_sc[k] + B u_sc[k] + c`` by ridge least
  squares on min-max scaled states and inputs (affine, so gravity needs no
  trick).
* :class:`EDMDc`: a fixed dictionary ``psi(s) = [s_sc, rbf_1..rbf_K(s_sc), 1]``
  (Gaussian RBFs with centres from k-means on the training states, width
  the median distance between centres), lifted dynamics ``psi' = A psi + B u_sc``
  fitted by ridge least squares, state read from the first ``ds`` entries
  (the standard EDMD predictor: propagated linearly, not re-lifted).
* :class:`NominalModel`: RK4 of :mod:`dkmpc.plant.nominal` with
  the vehicle's constants, commanded rotor speeds taken as
  the rotor speeds (no motor lag, no aerodynamics).
"""

from __future__ import annotations

import numpy as np

from dkmpc.data.flight import FlightSet
from dkmpc.data.scaling import fit_flights
from dkmpc.data.windows import model_states
from dkmpc.errors import DataFormatError
from dkmpc.plant.nominal import rk4_step
from dkmpc.plant.profiles import PELICAN
from dkmpc.plant.vehicle import Vehicle


def _pairs(fs: FlightSet, rotor_states: bool, max_pairs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s0, s1, u0 = [], [], []
    for f in fs:
        s = model_states(f, rotor_states)
        s0.append(s[:-1])
        s1.append(s[1:])
        u0.append(f.u[:-1])
    if not s0:
        raise DataFormatError("cannot fit a baseline on an empty flight set")
    s0, s1, u0 = np.concatenate(s0), np.concatenate(s1), np.concatenate(u0)
    if s0.shape[0] > max_pairs:
        idx = np.linspace(0, s0.shape[0] - 1, max_pairs).astype(int)
        s0, s1, u0 = s0[idx], s1[idx], u0[idx]
    return s0, s1, u0


def _ridge(x: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    g = x.T @ x / x.shape[0] + ridge * np.eye(x.shape[1])
    return np.linalg.lstsq(g, x.T @ y / x.shape[0], rcond=None)[0]


class DMDc:
    """Affine DMD with control on scaled states and inputs.

    Args:
        rotor_states: use the 16-state (with measured rotor speeds).
        ridge: ridge weight of the least-squares fit.
    """

    def __init__(self, rotor_states: bool = False, ridge: float = 0.0) -> None:
        self.rotor_states = rotor_states
        self.ridge = ridge
        self.name = "dmdc16" if rotor_states else "dmdc"

    def fit(self, train_fs: FlightSet, max_pairs: int = 500_000) -> DMDc:
        """Fit on the training flights; returns ``self``."""
        self.s_scaler, self.u_scaler = fit_flights(train_fs, self.rotor_states)
        s0, s1, u0 = _pairs(train_fs, self.rotor_states, max_pairs)
        x0, x1 = self.s_scaler.transform(s0), self.s_scaler.transform(s1)
        uu = self.u_scaler.transform(u0)
        theta = _ridge(np.hstack([x0, uu, np.ones((len(x0), 1))]), x1, self.ridge)
        ds = x0.shape[1]
        self.A, self.B, self.c = theta[:ds].T, theta[ds : ds + 4].T, theta[-1]
        return self

    def rollout(self, s0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(N, ds)``, ``(N, L, 4)`` -> ``(N, L+1, ds)`` predicted states."""
        x = self.s_scaler.transform(s0)
        u_sc = self.u_scaler.transform(u)
        out = [x]
        for k in range(u_sc.shape[1]):
            x = x @ self.A.T + u_sc[:, k] @ self.B.T + self.c
            out.append(x)
        return self.s_scaler.inverse_transform(np.stack(out, axis=1))


class EDMDc:
    """EDMD with control on a fixed dictionary: state, Gaussian RBFs, constant.

    Args:
        n_rbf: number of RBF observables.
        rotor_states: use the 16-state.
        ridge: ridge weight.
        seed: seeds the k-means centre selection.
    """

    def __init__(self, n_rbf: int = 100, rotor_states: bool = False, ridge: float = 1e-6, seed: int = 0) -> None:
        self.n_rbf = n_rbf
        self.rotor_states = rotor_states
        self.ridge = ridge
        self.seed = seed
        self.name = "edmd16" if rotor_states else "edmd"

    def lift(self, x_sc: np.ndarray) -> np.ndarray:
        """``(N, ds)`` scaled states -> ``(N, ds + n_rbf + 1)`` observables."""
        d2 = (x_sc**2).sum(1)[:, None] + (self.centers**2).sum(1)[None] - 2 * x_sc @ self.centers.T
        d2 = np.maximum(d2, 0.0)
        rbf = np.exp(-d2 / (2 * self.width**2))
        return np.hstack([x_sc, rbf, np.ones((len(x_sc), 1))])

    def fit(self, train_fs: FlightSet, max_pairs: int = 100_000) -> EDMDc:
        """Fit on the training flights; returns ``self``."""
        from sklearn.cluster import KMeans

        self.s_scaler, self.u_scaler = fit_flights(train_fs, self.rotor_states)
        s0, s1, u0 = _pairs(train_fs, self.rotor_states, max_pairs)
        x0, x1 = self.s_scaler.transform(s0), self.s_scaler.transform(s1)
        sub = x0[np.linspace(0, len(x0) - 1, min(len(x0), 20_000)).astype(int)]
        km = KMeans(n_clusters=self.n_rbf, n_init=1, random_state=self.seed).fit(sub)  # pyright: ignore[reportArgumentType] (stub says str)
        self.centers = km.cluster_centers_
        dc = np.sqrt(((self.centers[:, None] - self.centers[None]) ** 2).sum(-1))
        self.width = float(np.median(dc[np.triu_indices(self.n_rbf, 1)]))
        z0, z1 = self.lift(x0), self.lift(x1)
        uu = self.u_scaler.transform(u0)
        theta = _ridge(np.hstack([z0, uu]), z1, self.ridge)
        nz = z0.shape[1]
        self.A, self.B = theta[:nz].T, theta[nz:].T
        self.ds = x0.shape[1]
        return self

    def rollout(self, s0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(N, ds)``, ``(N, L, 4)`` -> ``(N, L+1, ds)`` predicted states."""
        z = self.lift(self.s_scaler.transform(s0))
        u_sc = self.u_scaler.transform(u)
        out = [z[:, : self.ds]]
        for k in range(u_sc.shape[1]):
            z = z @ self.A.T + u_sc[:, k] @ self.B.T
            out.append(z[:, : self.ds])
        return self.s_scaler.inverse_transform(np.stack(out, axis=1))


class NominalModel:
    """The first-principles model (RK4 at ``dt_s``), 12-state, commands as rotor speeds."""

    name = "nominal"
    rotor_states = False

    def __init__(self, dt_s: float = 0.01, vehicle: Vehicle = PELICAN) -> None:
        self.dt_s = dt_s
        self.vehicle = vehicle

    def rollout(self, s0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``(N, 12)``, ``(N, L, 4)`` -> ``(N, L+1, 12)`` predicted states."""
        x = np.asarray(s0, dtype=float)[:, :12]
        out = [x]
        with np.errstate(all="ignore"):  # a diverging prediction is a result, reported as such
            for k in range(u.shape[1]):
                x = rk4_step(x, u[:, k], self.dt_s, self.vehicle)
                out.append(x)
        return np.stack(out, axis=1)


def fit_baselines(
    train_fs: FlightSet, dt_s: float | None = None, *, rotor_variants: bool = True, vehicle: Vehicle = PELICAN
) -> dict[str, object]:
    """The baselines fitted on ``train_fs``: ``dmdc``, ``edmd``, ``nominal`` (12-state),
    plus ``dmdc16`` and ``edmd16`` (with measured rotor speeds) when asked and available."""
    out: dict[str, object] = {
        "dmdc": DMDc().fit(train_fs),
        "edmd": EDMDc().fit(train_fs),
        "nominal": NominalModel(dt_s or train_fs.dt_s, vehicle),
    }
    if rotor_variants and train_fs.has_rotor_speeds:
        out["dmdc16"] = DMDc(rotor_states=True).fit(train_fs)
        out["edmd16"] = EDMDc(rotor_states=True).fit(train_fs)
    return out
