"""Condition names: the grammar, what each atom sets, and the refusals."""

import pytest

from dkmpc.errors import ConfigError
from dkmpc.experiments.conditions import Condition, parse_conditions
from dkmpc.experiments.setup import PlantSpec
from dkmpc.plant.profiles import PELICAN
from dkmpc.sim.sensors import SensorModel


def _spec(name: str) -> PlantSpec:
    return Condition.parse(name).apply(PlantSpec())


def test_atoms_set_the_world():
    assert _spec("calm") == PlantSpec()
    assert _spec("wind6").wind_m_s == (6.0, 0.0, 0.0)
    assert _spec("gusts").gusts_sigma_m_s == 1.0 and _spec("gusts2.5").gusts_sigma_m_s == 2.5
    assert _spec("mass+20").mass_scale == pytest.approx(1.2)
    assert _spec("thrust-10").thrust_scale == pytest.approx(0.9)
    assert _spec("inertia+20").inertia_scale == pytest.approx(1.2)
    assert _spec("torque-5").torque_scale == pytest.approx(0.95)
    assert _spec("tau+50").motor_tau_scale == pytest.approx(1.5)
    assert _spec("noise").sensors == SensorModel.preset("nominal")
    assert _spec("noise2").sensors.noise.position_m == pytest.approx(0.02)
    assert _spec("delay2").act_delay_steps == 2 and _spec("mdelay3").meas_delay_steps == 3


def test_combinations():
    s = _spec("wind6+mass+20")
    assert s.wind_m_s == (6.0, 0.0, 0.0) and s.mass_scale == pytest.approx(1.2)
    s = _spec("mass+20+thrust-10+delay2+noise")
    assert (s.mass_scale, s.thrust_scale, s.act_delay_steps) == (pytest.approx(1.2), pytest.approx(0.9), 2)
    assert not s.sensors.perfect
    # wind adds to the base's
    base = PlantSpec(wind_m_s=(0.0, 1.0, 0.0))
    assert Condition.parse("wind3").apply(base).wind_m_s == (3.0, 1.0, 0.0)
    # the true plant is scaled, the nominal vehicle kept
    v = _spec("mass+20+inertia-20").true_vehicle()
    assert v.mass_kg == pytest.approx(1.2 * PELICAN.mass_kg) and v.ixx_kg_m2 == pytest.approx(0.8 * PELICAN.ixx_kg_m2)
    assert _spec("mass+20").vehicle == PELICAN


def test_random_conditions():
    assert [c.random for c in parse_conditions("calm,wind6,mass+20,delay3")] == [False] * 4
    assert [c.random for c in parse_conditions("gusts,noise,wind3+gusts")] == [True] * 3


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("windy", "cannot read"),
        ("wind", "cannot read"),
        ("mass20", "cannot read"),
        ("wind6mass+20", "expected '\\+'"),
        ("mass+20+mass-10", "twice"),
        ("thrust-100", "above -100"),
        ("thrust-60", "not a vehicle"),
        ("delay", "cannot read"),
    ],
)
def test_refusals(name, match):
    with pytest.raises(ConfigError, match=match):
        Condition.parse(name)


def test_lists():
    assert [c.name for c in parse_conditions("calm, wind3")] == ["calm", "wind3"]
    with pytest.raises(ConfigError, match="more than once"):
        parse_conditions("calm,calm")
    with pytest.raises(ConfigError, match="comma-separated"):
        parse_conditions("calm,,wind3")


def test_noaero_turns_the_aerodynamics_off():
    assert _spec("noaero").aero is False and _spec("calm").aero is True
    assert _spec("wind6+noaero") == PlantSpec(aero=False, wind_m_s=(6.0, 0.0, 0.0))


def test_a_world_file_says_what_the_atoms_cannot(tmp_path):
    world = tmp_path / "gusty.toml"
    world.write_text(
        'condition = "mass+20+delay1"\n'
        "wind_m_s = [2.0, -1.0, 0.5]\n"
        "gusts_sigma_m_s = 0.5\n"
        "drag_scale = 3\n"
        "sensors = [0.01, 0.5, 0.02, 1.0]\n"
        "meas_delay_steps = 2\n"
        "aero = true\n"
    )
    cond = Condition.from_toml(world)
    spec = cond.apply(PlantSpec())
    assert cond.name == str(world)
    assert spec.mass_scale == pytest.approx(1.2) and spec.act_delay_steps == 1 and spec.meas_delay_steps == 2
    assert spec.wind_m_s == (2.0, -1.0, 0.5) and spec.gusts_sigma_m_s == 0.5 and spec.drag_scale == 3.0
    assert spec.sensors == SensorModel.parse("0.01,0.5,0.02,1")
    assert cond.random  # gusts and noise draw random numbers
    # the file's fields win over its condition's
    world.write_text('condition = "mass+20"\nmass_scale = 1.5\n')
    assert Condition.from_toml(world).apply(PlantSpec()).mass_scale == 1.5
    # an empty file is the calm world
    world.write_text("")
    assert Condition.from_toml(world).apply(PlantSpec()) == PlantSpec()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("wind = 3\n", "unknown keys \\['wind'\\]"),
        ("wind_m_s = [1, 2]\n", r"\[vx, vy, vz\]"),
        ("aero = 1\n", "true or false"),
        ("act_delay_steps = 1.5\n", "integer number of steps"),
        ("act_delay_steps = 1000\n", "act_delay_steps"),
        ("mass_scale = 'big'\n", "expected a number"),
        ("thrust_scale = 0.3\n", "cannot hover|not a vehicle"),
        ("sensors = 'loud'\n", "loud"),
        ('condition = "windy"\n', "cannot read"),
        ("vehicle = 'pelican'\n", "unknown keys"),
        ("[wind\n", "not a readable TOML"),
    ],
)
def test_world_file_refusals(tmp_path, text, match):
    from dkmpc.errors import DkmpcError

    world = tmp_path / "w.toml"
    world.write_text(text)
    with pytest.raises(DkmpcError, match=match):
        Condition.from_toml(world)
