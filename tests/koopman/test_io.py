"""Model file: round trip, and ModelFileError on missing, truncated, foreign and garbage files."""

import json

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from dkmpc.data.windows import make_windows
from dkmpc.errors import ModelFileError
from dkmpc.koopman.config import preset
from dkmpc.koopman.io import load_model, load_numpy_model, model_info, read_model_file, save_model, weights_sha256
from dkmpc.plant.profiles import PELICAN


@pytest.fixture()
def saved(lin_fs, tmp_path, hover_model):
    cfg = preset("plain").replace(
        latent_dim=10, hidden=(8,), rotor_states=False, state_inclusive=False, init="near_stable"
    )
    m = hover_model(cfg, lin_fs)
    m.meta.update({"data_fingerprint": lin_fs.fingerprint()})
    path = save_model(tmp_path / "m.dkm", m, training=cfg.train, history={"train_total": [1.0, 0.5]})
    return m, path


def test_round_trip(saved, lin_fs):
    m, path = saved
    back = load_model(path)
    assert back.cfg == m.cfg
    for k, v in m.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k
    w = make_windows(lin_fs, 50, stride=101)
    np.testing.assert_array_equal(back.rollout(w.s[:, 0], w.u), m.rollout(w.s[:, 0], w.u))
    nk = load_numpy_model(path)
    np.testing.assert_allclose(nk.rollout(w.s[:, 0], w.u), m.rollout(w.s[:, 0], w.u), atol=1e-4)
    assert nk.meta["data_fingerprint"] == lin_fs.fingerprint()
    assert nk.vehicle == m.vehicle and nk.vehicle.motor_tau_s == PELICAN.motor_tau_s
    mf = read_model_file(path)
    assert mf.version == 3 and mf.spec == m.spec and mf.training == preset("plain").train.to_dict() | mf.training
    assert mf.info["history"] == {"train_total": [1.0, 0.5]} and mf.info["package_version"]
    assert mf.spec.state_units[:3] == ("m", "m", "m") and mf.spec.input_units == ("rad/s",) * 4
    assert mf.spec.dt_s == 0.01
    summary = model_info(path)
    assert summary["latent_dim"] == 10 and summary["spectral_radius"] == pytest.approx(
        float(np.max(np.abs(np.linalg.eigvals(m.A.weight.detach().double().numpy())))), rel=1e-6
    )
    assert summary["vehicle"] == {
        "name": "pelican",
        "hover_input_rad_s": [400.0] * 4,
        "motor_tau_s": 0.02,
        "u_min_rad_s": list(PELICAN.u_min),
        "u_max_rad_s": list(PELICAN.u_max),
    }
    json.dumps(summary)


def _v1_header(m) -> dict:
    """The metadata a version-1 file had: one flat config with the old training names."""
    old = {"recon_weight": "l1_recon", "linear_weight": "l2_linear", "stability_weight": "l3_stab"}
    flat = {**m.cfg.to_dict(), **{old.get(k, k): v for k, v in preset("plain").train.to_dict().items()}}
    info = {"state_names": list(m.state_names), "dt_s": 0.01, "meta": {"hover_input_rad_s": 412.0}}
    return {
        "format": "dkmpc-koopman-model",
        "format_version": "1",
        "config": json.dumps(flat),
        "info": json.dumps(info),
    }


def test_version_1_files_still_load(saved, tmp_path):
    m, _ = saved
    v1 = tmp_path / "v1.dkm"
    save_file({k: v.float().contiguous() for k, v in m.state_dict().items()}, str(v1), metadata=_v1_header(m))
    mf = read_model_file(v1)
    assert mf.version == 1 and mf.spec.model == m.cfg and mf.training["stability_weight"] == 1.0
    assert mf.spec.vehicle.name == "pelican" and mf.spec.vehicle.hover_input_rad_s == (412.0,) * 4
    back = load_model(v1)
    for k, v in m.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k
    assert model_info(v1)["format_version"] == 1


def test_non_finite_weights_are_refused(saved, tmp_path):
    m, path = saved
    tensors = {k: v.float().contiguous() for k, v in m.state_dict().items()}
    tensors["A.weight"] = torch.full_like(tensors["A.weight"], float("nan"))
    with safe_open(str(path), framework="pt") as f:
        header = f.metadata()
    bad = tmp_path / "nan.dkm"
    save_file(tensors, str(bad), metadata=header)
    with pytest.raises(ModelFileError, match="NaN or inf"):
        model_info(bad)


def _contents(path):
    """The header and the tensors of a model file, as safetensors reads them."""
    with safe_open(str(path), framework="pt") as f:
        return f.metadata(), {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is not iterable)


def test_weights_changed_after_writing_are_refused_and_a_version_2_file_still_loads(saved, tmp_path):
    _, path = saved
    header, tensors = _contents(path)
    assert header["weights_sha256"] == weights_sha256(tensors)
    flipped = dict(tensors)
    a = flipped["A.weight"].clone()
    a.view(torch.int32)[0, 0] ^= 1  # one bit of one weight: still finite, still loadable without the checksum
    flipped["A.weight"] = a
    bad = tmp_path / "flipped.dkm"
    save_file(flipped, str(bad), metadata=header)
    with pytest.raises(ModelFileError, match="do not match their SHA-256"):
        load_model(bad)
    # a version-2 file (written before the checksum) has none and loads as it was
    old = {k: v for k, v in header.items() if k != "weights_sha256"} | {"format_version": "2"}
    v2 = tmp_path / "v2.dkm"
    save_file(tensors, str(v2), metadata=old)
    assert read_model_file(v2).version == 2
    # but a version-3 file without one is not dkmpc's
    v3 = tmp_path / "v3.dkm"
    save_file(tensors, str(v3), metadata={k: v for k, v in header.items() if k != "weights_sha256"})
    with pytest.raises(ModelFileError, match="no weights_sha256"):
        read_model_file(v3)


def test_info_that_is_not_an_object_is_refused(saved, tmp_path):
    _, path = saved
    header, tensors = _contents(path)
    for info in ("[]", '"text"', '{"meta": []}'):
        bad = tmp_path / "info.dkm"
        save_file(tensors, str(bad), metadata=header | {"info": info})
        with pytest.raises(ModelFileError, match="broken metadata"):
            model_info(bad)


def test_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="no such"):
        load_model(tmp_path / "nope.dkm")


def test_truncated_file(saved, tmp_path):
    _, path = saved
    data = path.read_bytes()
    for cut in (4, len(data) // 2, len(data) - 8):
        bad = tmp_path / f"cut{cut}.dkm"
        bad.write_bytes(data[:cut])
        with pytest.raises(ModelFileError):
            load_model(bad)


def test_garbage_file(tmp_path):
    bad = tmp_path / "garbage.dkm"
    bad.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(ModelFileError):
        load_model(bad)
    pickle_like = tmp_path / "p.dkm"
    pickle_like.write_bytes(b"\x80\x04\x95" + b"\x00" * 64)
    with pytest.raises(ModelFileError):
        load_model(pickle_like)


def test_foreign_safetensors_file(tmp_path):
    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(3)}, str(foreign), metadata={"format": "something-else"})
    with pytest.raises(ModelFileError, match="format"):
        load_model(foreign)


def test_newer_version_and_broken_metadata(saved, tmp_path):
    m, _path = saved
    tensors = {k: v.float().contiguous() for k, v in m.state_dict().items()}
    cfg = _v1_header(m)["config"]
    newer = tmp_path / "newer.dkm"
    save_file(
        tensors,
        str(newer),
        metadata={"format": "dkmpc-koopman-model", "format_version": "99", "config": cfg, "info": "{}"},
    )
    with pytest.raises(ModelFileError, match="version 99"):
        load_model(newer)
    broken = tmp_path / "broken.dkm"
    save_file(
        tensors,
        str(broken),
        metadata={
            "format": "dkmpc-koopman-model",
            "format_version": "1",
            "config": cfg.replace("latent_dim", "latent_size"),
            "info": "{}",
        },
    )
    with pytest.raises(ModelFileError, match="metadata"):
        load_model(broken)
    wrong = tmp_path / "wrong.dkm"
    del tensors["A.weight"]
    save_file(
        tensors,
        str(wrong),
        metadata={
            "format": "dkmpc-koopman-model",
            "format_version": "1",
            "config": cfg,
            "info": json.dumps({"dt_s": 0.01}),
        },
    )
    with pytest.raises(ModelFileError, match="do not match"):
        load_model(wrong)
