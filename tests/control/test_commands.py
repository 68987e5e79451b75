"""``dkmpc control info`` on a real model file."""

import json

import numpy as np
import pytest

from dkmpc.cli import main
from dkmpc.cli.control import control_info
from dkmpc.plant.profiles import PELICAN


@pytest.fixture
def model_file(tmp_path):
    from dkmpc.koopman.batches import init_dynamics_near_stable
    from dkmpc.koopman.config import ModelConfig
    from dkmpc.koopman.io import save_model
    from dkmpc.koopman.model import DeepKoopman

    cfg = ModelConfig(
        latent_dim=24, hidden=(16,), rotor_states=True, thrust_features=False, kinematic_rows=False, heading_frame=False
    )
    s_half = np.array([3, 3, 3, 0.6, 0.6, 3.2, 3, 3, 2, 4, 4, 2] + [300.0] * 4)
    s_center = np.concatenate([np.zeros(12), np.full(4, 500.0)])
    model = DeepKoopman(
        cfg,
        s_center=s_center,
        s_half=s_half,
        u_center=np.full(4, 500.0),
        u_half=np.full(4, 300.0),
        hover_state=s_center,
    )
    init_dynamics_near_stable(model, 0)
    return save_model(tmp_path / "m.dkm", model)


def test_info_json_reports_the_qp(model_file, capsys):
    assert main(["control", "info", str(model_file), "--horizon", "7", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["latent_dim"] == 24 and info["horizon"] == 7 and info["solver"] == "daqp"
    # the default preset is what the experiments fly: 5 soft limits (roll, pitch, vx, vy, vz), one slack each,
    # from the vehicle (tilt: 60 % of the thrust beyond the weight holds altitude) and the model's training
    # speeds (x 1.25: s_half 3, 2 here)
    tilt = float(np.arccos(1.0 / (1.0 + 0.6 * (PELICAN.thrust_to_weight - 1.0))))
    assert info["preset"] == "default"
    assert info["state_limits"] == pytest.approx({"roll": tilt, "pitch": tilt, "vx": 3.75, "vy": 3.75, "vz": 2.5})
    assert info["variables"] == 28 + 5 and info["constraints"] == 2 * 7 * 5 and info["hessian_shape"] == [33, 33]
    assert info["integral"] == {"k_i_per_s": 3.0, "turn_rate_rad_s": 2.0, "path_share": 0.5, "max_shift_m": 0.5}
    assert main(["control", "info", str(model_file), "--horizon", "7", "--preset", "plain", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["variables"] == 28 and info["constraints"] == 0 and info["hessian_shape"] == [28, 28]
    assert info["integral"] is None and info["feedforward_tilt_rad"] is None
    assert (
        main(
            [
                "control",
                "info",
                "--model",
                str(model_file),
                "--horizon",
                "5",
                "--tilt-max-rad",
                "0.4",
                "--solver",
                "osqp",
                "--json",
            ]
        )
        == 0
    )
    info = json.loads(capsys.readouterr().out)
    # 20 inputs + one slack per limited state (the preset's 5, with roll and pitch at 0.4)
    assert info["variables"] == 25 and info["constraints"] == 2 * 5 * 5 and info["solver"] == "osqp"
    assert info["state_limits"]["roll"] == 0.4


def test_info_human_output(model_file, capsys):
    assert main(["control", "info", str(model_file), "--horizon", "3"]) == 0
    out = capsys.readouterr().out
    assert "latent dimension   24" in out and "QP variables       17" in out and "daqp" in out


def test_missing_model_file_is_a_clean_error(tmp_path, capsys):
    assert main(["control", "info", str(tmp_path / "nope.dkm"), "--horizon", "5"]) == 2
    err = capsys.readouterr().err
    assert "no such model file" in err and "Traceback" not in err
    assert main(["control", "info", "--horizon", "5"]) == 2
    assert main(["control", "info", str(tmp_path), "--horizon", "5"]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert main(["control", "info", str(tmp_path / "nope.dkm"), "--horizon", "1000"]) == 2
    assert "--horizon" in capsys.readouterr().err


def test_control_info_function(km):
    info = control_info(km.hover(n_features=4), 6, "plain")
    assert info["variables"] == 24 and info["latent_dim"] == 16 and not info["rotor_states"]
