"""The heading frame: known answers, and the same numbers as the model's own frame functions."""

from __future__ import annotations

import math

import numpy as np

from dkmpc.control.dkmpc.frame import HeadingFrame
from dkmpc.koopman.numpy_model import heading_positions, to_heading_frame


def _origin(x0, y0, yaw0, width=12):
    o = np.zeros(width)
    o[0], o[1], o[5] = x0, y0, yaw0
    return o


def test_a_quarter_turn_maps_ahead_to_the_frames_x_axis():
    fr = HeadingFrame(12).at(_origin(1.0, 2.0, math.pi / 2))
    s = np.zeros(12)
    s[:3], s[5], s[6:9] = (1.0, 3.0, 0.7), math.pi / 2 + 0.1, (0.0, 2.0, -0.5)
    out = fr.states(s)
    np.testing.assert_allclose(out[:3], [1.0, 0.0, 0.7], atol=1e-15)  # one metre ahead of the origin
    np.testing.assert_allclose(out[5], 0.1, atol=1e-15)
    np.testing.assert_allclose(out[6:9], [2.0, 0.0, -0.5], atol=1e-15)  # flying straight ahead
    np.testing.assert_allclose(fr.positions(s[:3]), [1.0, 0.0, 0.7], atol=1e-15)
    np.testing.assert_allclose(fr.states(out, inverse=True), s, atol=1e-15)


def test_states_and_positions_equal_the_models_frame_functions():
    rng = np.random.default_rng(2)
    for width in (12, 16):
        fr = HeadingFrame(width)
        for _ in range(5):
            o = rng.normal(size=width)
            fr.at(o)
            s = rng.normal(size=(7, width))
            np.testing.assert_allclose(fr.states(s), to_heading_frame(s, o), rtol=0, atol=1e-14)
            np.testing.assert_allclose(fr.states(s, inverse=True), to_heading_frame(s, o, inverse=True), atol=1e-14)
            p = rng.normal(size=(4, 2, 3))  # obstacle centres over a window: (steps, spheres, 3)
            np.testing.assert_allclose(fr.positions(p), heading_positions(p, o), rtol=0, atol=1e-14)
            np.testing.assert_allclose(fr.positions(p, inverse=True), heading_positions(p, o, inverse=True), atol=1e-14)
            assert not np.allclose(fr.positions(p), p)  # the frame moved them
