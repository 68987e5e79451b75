"""Loads the shared fakes (tests/sim/fakes.py) by path, so tests/experiments can use them too."""

import importlib.util
import sys
from pathlib import Path

import pytest


def load_fakes():
    name = "dkmpc_sim_test_fakes"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("fakes.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


@pytest.fixture
def fakes():
    return load_fakes()
