"""Loads the closed-loop fakes of tests/sim/fakes.py by path."""

import importlib.util
import sys
from pathlib import Path

import pytest


@pytest.fixture
def fakes():
    name = "dkmpc_sim_test_fakes"
    if name not in sys.modules:
        path = Path(__file__).resolve().parent.parent / "sim" / "fakes.py"
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]
