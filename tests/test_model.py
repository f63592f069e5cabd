"""Model files: bundled models, exact angles, and the catalogue of broken files."""
from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import pytest

from sdt_sym import ModelError, bundled_models, load_model
from sdt_sym.model import Angle, parse_angle

BAD = sorted((Path(__file__).parent / "bad_models").glob("*.toml"))


def test_bundled_models_load():
    names = bundled_models()
    assert {"sdt", "puma560", "planar_2r", "arm7"} <= set(names)
    for name in names:
        m = load_model(name)
        assert m.name == name
        assert m.n == len(m.joints) > 0
        assert len(m.sha256) == 64


def test_sdt_carries_the_papers_actuators():
    # Source: the paper, Section 4 (see docs/PAPER.md, "Actuators").
    m = load_model("sdt")
    assert m.joint_names == ("planetary", "yaw", "roll", "pitch")
    act = [j.actuator for j in m.joints]
    assert [a.rotor_inertia for a in act] == [291e-4, 173e-2, 53.1e-2, 53.1e-2]
    assert [a.gear_ratio for a in act] == [67.2, 1.0, 1.0, 1.0]
    assert [a.rated_torque for a in act] == [37.0, 2380.0, 1350.0, 1350.0]
    assert act[0].rated_speed == pytest.approx(3000 * 2 * math.pi / 60)
    assert [a.rated_speed for a in act[1:]] == [8.38, 6.91, 6.91]
    assert m.lowest_natural_frequency == 65.99
    assert [p.name for p in m.points] == ["pilot_head"]


def test_model_is_immutable():
    m = load_model("sdt")
    with pytest.raises(AttributeError):
        m.name = "other"  # type: ignore[misc]
    with pytest.raises(AttributeError):
        m.joints[0].link.mass = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("text, pi_coeff", [
    ("pi/2", Fraction(1, 2)), ("-pi/2", Fraction(-1, 2)), ("pi", Fraction(1)),
    ("3*pi/4", Fraction(3, 4)), ("-(pi/3)", Fraction(-1, 3)), ("pi/2 + pi/4", Fraction(3, 4)),
    ("0.5*pi", Fraction(1, 2)),
])
def test_exact_angle_strings(text, pi_coeff):
    a = parse_angle(text)
    assert a == Angle(pi_coeff, Fraction(0))
    assert a.value == pytest.approx(float(pi_coeff) * math.pi, abs=1e-15)


def test_float_angles_near_multiples_of_half_pi_become_exact():
    assert parse_angle(math.pi / 2) == Angle(Fraction(1, 2))
    assert parse_angle(-math.pi / 2 + 5e-13) == Angle(Fraction(-1, 2))
    assert parse_angle(0.0) == Angle(Fraction(0))
    # 1e-9 away is a different angle, kept as the decimal it was written as
    assert parse_angle(math.pi / 2 + 1e-9).pi_coeff == 0
    assert parse_angle(0.3) == Angle(Fraction(0), Fraction(3, 10))


@pytest.mark.parametrize("text", ["pi*pi", "1/pi", "pi/0", "sin(pi)", "pi +", "(pi", "2 3",
                                  "__import__('os')", ""])
def test_angle_strings_are_parsed_not_evaluated(text):
    with pytest.raises(ValueError):
        parse_angle(text)


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_broken_model_catalogue(path):
    first = path.read_text().splitlines()[0]
    assert first.startswith("# expect: ")
    expected = first[len("# expect: "):].replace("{file}", str(path))
    with pytest.raises(ModelError) as exc:
        load_model(path)
    lines = str(exc.value).splitlines()
    assert any(line.startswith(expected) for line in lines), f"got: {lines}"
    assert all(line.startswith(str(path) + ": ") for line in lines)


def test_every_problem_gets_its_own_line(tmp_path):
    text = (Path(__file__).parent / "bad_models" / "zero_mass.toml").read_text()
    text = text.replace("gear_ratio = 50.0", "gear_ratio = 0.0").replace("a = 0.4", 'a = "x"')
    f = tmp_path / "two.toml"
    f.write_text(text)
    with pytest.raises(ModelError) as exc:
        load_model(f)
    assert len(exc.value.problems) == 3
    assert all("\n" not in p for p in exc.value.problems)


def test_unknown_bundled_name_suggests():
    with pytest.raises(ModelError, match="did you mean 'puma560'"):
        load_model("puma650")


def test_missing_file():
    with pytest.raises(ModelError, match="cannot read the file"):
        load_model("/nonexistent/robot.toml")
