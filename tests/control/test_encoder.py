"""The hot-path encoder computes exactly what NumpyKoopman.encode computes."""

import numpy as np
import pytest

from dkmpc.control.dkmpc.encoder import FastEncoder


@pytest.mark.parametrize("activation", ["tanh", "relu", "elu"])
@pytest.mark.parametrize("inclusive", [True, False])
@pytest.mark.parametrize("hidden", [(9, 7), (5,), ()])
def test_matches_numpy_model(km, activation, inclusive, hidden):
    rng = np.random.default_rng(0)
    m = km.hover(n_features=6, hidden=hidden, rotor_states=True, seed=4)
    m.activation = activation
    m.state_inclusive = inclusive
    m.z_offset = rng.normal(size=m.latent_dim if inclusive else 6)
    if not inclusive:
        m.A, m.B = np.eye(6), np.zeros((6, 4))
    s = rng.normal(size=(3, 16)) * m.s_half + m.s_center
    enc = FastEncoder(m, max_rows=3)
    for rows in (1, 2, 3):
        out = np.empty((rows, m.latent_dim))
        np.testing.assert_allclose(enc.encode(s[:rows], out), m.encode(s[:rows]), rtol=0, atol=1e-12)


def test_no_layers(km):
    m = km.linear(0.5 * np.eye(3), np.ones((3, 4)), s_half=[1.0, 2.0, 4.0])
    m.s_center = np.array([0.5, 0.0, -1.0])
    m.z_offset = np.array([0.1, 0.2, 0.3])
    s = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(FastEncoder(m).encode(s, np.empty((1, 3))), m.encode(s), atol=1e-14)
