"""dkmpc: deep Koopman model predictive control for quadrotors."""

__version__ = "0.1.0"
