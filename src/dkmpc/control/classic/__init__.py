"""The classic controllers the experiments compare against: RotorPy's geometric SE3 (one vehicle and
batched) and LQR on the nominal model."""
