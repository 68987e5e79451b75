"""``import dkmpc``: the few names a script needs, and the README's Python example run as written."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import dkmpc
from dkmpc.errors import ConfigError

README = Path(__file__).resolve().parents[1] / "README.md"


def test_import_dkmpc_is_light_and_the_names_load_when_asked_for():
    code = "import sys, dkmpc; print('torch' in sys.modules, 'rotorpy' in sys.modules, dkmpc.__version__)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[:2] == ["False", "False"] and out[2] == dkmpc.__version__
    assert {"pilot", "simulate", "metrics", "circle", "RotorPyPlant", "vehicle"} <= set(dir(dkmpc))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        dkmpc.nope  # noqa: B018


def test_a_pilot_by_an_unknown_name_or_of_another_vehicle_is_refused():
    with pytest.raises(ConfigError, match="expected one of"):
        dkmpc.pilot("pid")
    with pytest.raises(ConfigError, match="cannot fly the 'crazyflie'"):
        dkmpc.pilot("dkmpc", vehicle="crazyflie")


@pytest.mark.slow
def test_the_readmes_python_example_runs_as_written_from_an_empty_folder(tmp_path):
    block = re.search(r"```python\n(.*?)```", README.read_text(), re.S)
    assert block is not None, "the README has no python block"
    (tmp_path / "example.py").write_text(block.group(1))
    run = subprocess.run(
        [sys.executable, "example.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False
    )
    assert run.returncode == 0, run.stderr[-2000:]
    rmse = dict(re.findall(r"^(\S+): RMSE ([\d.]+) cm, crashed: False$", run.stdout, re.M))
    assert set(rmse) == {"DK-MPC", "SE3"}, run.stdout
    # what the README says it prints, to the printed digits
    assert f"DK-MPC: RMSE {rmse['DK-MPC']} cm" in README.read_text() and float(rmse["DK-MPC"]) < 1.0
    assert f"SE3: RMSE {rmse['SE3']} cm" in README.read_text()
