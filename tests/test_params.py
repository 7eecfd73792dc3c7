"""AcrobotParams: validation at construction, the note's constants a...e, and file loading."""

from __future__ import annotations

import json
import math

import pytest

from atlas_balance import AcrobotParams, ParameterError, load_params
from atlas_balance.errors import InputError

SEED = dict(m1=1.0, m2=1.0, L1=1.0, Lc1=0.5, Lc2=0.5, Ic1=1.0 / 12.0, Ic2=1.0 / 12.0)


def test_seed_example_constants_match_the_note(seed_params):
    p = seed_params
    g = 9.81
    # a = Ic1 + m1 Lc1^2 + m2 L1^2, b = Ic2 + m2 Lc2^2, c = m2 L1 Lc2, d, e (note, eqs. 1-3)
    assert p.a == pytest.approx(1 / 12 + 0.25 + 1.0, rel=1e-15)
    assert p.b == pytest.approx(1 / 12 + 0.25, rel=1e-15)
    assert p.c == pytest.approx(0.5, rel=1e-15)
    assert p.d == pytest.approx(-0.5 * g - g, rel=1e-15)
    assert p.e == pytest.approx(-0.5 * g, rel=1e-15)
    assert p.constants == (p.a, p.b, p.c, p.d, p.e)
    assert p.total_mass == 2.0


def test_constants_are_derived_not_stored():
    p = AcrobotParams(**SEED)
    q = p.scaled(m2=2.0)
    assert q.m2 == 2.0 and p.m2 == 1.0
    assert q.c == pytest.approx(2.0 * p.c)
    assert q.b == pytest.approx(1 / 12 + 2.0 * 0.25)


def test_params_are_frozen(seed_params):
    with pytest.raises(Exception):
        seed_params.m1 = 2.0  # type: ignore[misc]


def test_parameter_error_is_an_input_error():
    assert issubclass(ParameterError, InputError)


@pytest.mark.parametrize(
    "field, value",
    [
        ("m1", 0.0), ("m1", -1.0), ("m2", 0.0), ("m2", -0.5),
        ("Ic1", -1e-6), ("Ic2", -1.0),
        ("L1", 0.0), ("L1", -1.0),
        ("g", 0.0), ("g", -9.81),
        ("m1", math.nan), ("m2", math.inf), ("L1", -math.inf), ("Lc1", math.nan),
        ("Lc2", math.inf), ("Ic1", math.nan), ("g", math.nan),
        ("m1", "heavy"), ("Lc2", None),
    ],
)
def test_invalid_values_raise_parameter_error_naming_the_field(field, value):
    with pytest.raises(ParameterError) as info:
        AcrobotParams(**{**SEED, field: value})
    assert f"{field}=" in str(info.value)


def test_zero_inertia_is_allowed():
    p = AcrobotParams(**{**SEED, "Ic1": 0.0, "Ic2": 0.0})
    assert p.a == pytest.approx(1.25)


def test_numeric_strings_are_converted_to_float():
    p = AcrobotParams(**{**SEED, "m1": "2"})
    assert p.m1 == 2.0 and isinstance(p.m1, float)


def test_scaled_rejects_unknown_field(seed_params):
    with pytest.raises(ParameterError, match="mass"):
        seed_params.scaled(mass=2.0)
    with pytest.raises(ParameterError, match="m1"):
        seed_params.scaled(m1=-1.0)


def test_round_trip_through_toml(tmp_path, seed_params):
    f = tmp_path / "p.toml"
    f.write_text(seed_params.to_toml())
    assert "[acrobot]" in f.read_text()
    assert AcrobotParams.from_file(f) == seed_params
    assert load_params(str(f)) == seed_params


def test_toml_top_level_and_acrobot_table(tmp_path):
    top = tmp_path / "top.toml"
    top.write_text("\n".join(f"{k} = {v!r}" for k, v in SEED.items()) + "\ng = 9.8\n")
    p = AcrobotParams.from_file(top)
    assert p.g == 9.8 and p.Ic1 == pytest.approx(1 / 12)
    tab = tmp_path / "tab.toml"
    tab.write_text("[acrobot]\n" + "\n".join(f"{k} = {v!r}" for k, v in SEED.items()) + "\n")
    assert AcrobotParams.from_file(tab) == AcrobotParams(**SEED)


def test_json_top_level_and_acrobot_table(tmp_path):
    f = tmp_path / "p.json"
    f.write_text(json.dumps(SEED))
    assert AcrobotParams.from_file(f) == AcrobotParams(**SEED)
    f2 = tmp_path / "q.JSON"
    f2.write_text(json.dumps({"acrobot": {**SEED, "g": 1.62}}))
    assert AcrobotParams.from_file(f2).g == 1.62


def test_integer_values_are_accepted(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("m1 = 1\nm2 = 2\nL1 = 1\nLc1 = 0.5\nLc2 = 0.5\nIc1 = 0\nIc2 = 0\n")
    assert AcrobotParams.from_file(f).m2 == 2.0


@pytest.mark.parametrize(
    "name, text, match",
    [
        ("bad.toml", "m1 = = 1\n", "malformed"),
        ("bad.toml", "[acrobot\nm1 = 1\n", "malformed"),
        ("bad.json", "{\"m1\": 1,", "malformed"),
        ("bad.json", "[1, 2, 3]", "expected a table"),
        ("miss.toml", "m1 = 1\nm2 = 1\n", "missing parameter"),
        ("unk.toml", "\n".join(f"{k} = {v!r}" for k, v in SEED.items()) + "\nmass = 3\n", "mass"),
        ("str.toml", "\n".join(f"{k} = {v!r}" for k, v in SEED.items() if k != "m1") + "\nm1 = 'one'\n", "m1"),
        ("bool.json", json.dumps({**SEED, "m1": True}), "m1"),
        ("neg.toml", "\n".join(f"{k} = {v!r}" for k, v in {**SEED, "m2": -1.0}.items()), "m2"),
        ("nan.toml", "\n".join(f"{k} = {v!r}" for k, v in SEED.items() if k != "L1") + "\nL1 = nan\n", "L1"),
    ],
)
def test_bad_files_raise_parameter_error(tmp_path, name, text, match):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(ParameterError, match=match):
        AcrobotParams.from_file(f)


def test_unknown_key_in_acrobot_table(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[acrobot]\n" + "\n".join(f"{k} = {v!r}" for k, v in SEED.items()) + "\nIc3 = 1.0\n")
    with pytest.raises(ParameterError, match="Ic3"):
        AcrobotParams.from_file(f)


def test_missing_file_and_unknown_format(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        AcrobotParams.from_file(tmp_path / "absent.toml")
    f = tmp_path / "p.yaml"
    f.write_text("m1: 1\n")
    with pytest.raises(ParameterError, match="unknown format"):
        AcrobotParams.from_file(f)


@pytest.mark.parametrize("spec", ["seed-example", "seed_example", "seed"])
def test_load_params_presets(spec, seed_params):
    assert load_params(spec) == seed_params


def test_load_params_unknown_preset_names_it():
    with pytest.raises(ParameterError, match="'atlas-v9'"):
        load_params("atlas-v9")


def test_non_utf8_file_raises_parameter_error(tmp_path):
    f = tmp_path / "binary.toml"
    f.write_bytes(b"\xff\xfe\x00m1 = 1\n")
    with pytest.raises(ParameterError, match="binary.toml"):
        AcrobotParams.from_file(f)


@pytest.mark.parametrize("change, names", [
    (dict(Lc1=0.0, Ic1=0.0, Ic2=0.0), ("Lc1", "Ic1", "Ic2")),  # point masses, link 1's at the ankle
    (dict(Lc2=0.0, Ic2=0.0), ("Lc2", "Ic2")),  # link 2 all at the waist axis: b = 0
])
def test_a_singular_robot_is_refused_at_construction_naming_the_parameters(change, names):
    """det M(q2) = a b - c^2 cos^2 q2 must stay > 0 for every q2 (its minimum is at q2 = 0)."""
    base = AcrobotParams.seed_example().to_dict()
    with pytest.raises(ParameterError, match="singular") as e:
        AcrobotParams(**{**base, **change})
    assert all(n in str(e.value) for n in names)


def test_the_smallest_det_m_is_the_one_checked():
    """A robot just off the singular set is accepted and its det M is positive at every q2."""
    import numpy as np

    from atlas_balance import mass_matrix

    p = AcrobotParams(**{**AcrobotParams.seed_example().to_dict(), "Lc1": 0.0, "Ic1": 0.0, "Ic2": 1e-3})
    q2 = np.linspace(-np.pi, np.pi, 721)
    det = np.linalg.det(mass_matrix(p, np.column_stack([np.zeros_like(q2), q2])))
    assert det.min() > 0 and det.min() == pytest.approx(p.a * p.b - p.c**2, rel=1e-9)


def test_parameters_whose_constants_overflow_name_the_parameter():
    base = AcrobotParams.seed_example().to_dict()
    with pytest.raises(ParameterError, match=r"m1=1e\+300.*overflow"):
        AcrobotParams(**{**base, "m1": 1e300})


def _seed_text(**replace) -> str:
    """SEED as TOML lines, keys renamed by ``replace`` {old: new}."""
    return "\n".join(f"{replace.get(k, k)} = {v!r}" for k, v in SEED.items()) + "\n"


@pytest.mark.parametrize("text, says", [
    (_seed_text(Lc2="Lc_2"), ["unknown parameter(s) Lc_2 (did you mean Lc2?)", "missing parameter(s) Lc2"]),
    (_seed_text(Ic1="ic1"), ["unknown parameter(s) ic1 (did you mean Ic1?)", "missing parameter(s) Ic1"]),
    (_seed_text() + "G = 9.8\n", ["unknown parameter(s) G (did you mean g?)"]),
    (_seed_text() + "robt = 'atlas'\n", ["unknown parameter(s) robt (did you mean robot?)"]),
    (_seed_text() + "colour = 3\n", ["unknown parameter(s) colour (the parameters: m1, m2"]),
])
def test_a_misspelt_key_is_named_with_a_did_you_mean_beside_the_missing_one(tmp_path, text, says):
    f = tmp_path / "p.toml"
    f.write_text(text)
    with pytest.raises(ParameterError) as err:
        AcrobotParams.from_file(f)
    message = str(err.value)
    for s in says:
        assert s in message, (s, message)
    if "colour" in text:
        assert "did you mean" not in message  # nothing close: no guess


def test_a_top_level_file_may_carry_an_identification_table(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(_seed_text() + "\n[identification]\nstance = 'left'\n")
    assert AcrobotParams.from_file(f) == AcrobotParams(**SEED)


def test_a_folder_given_as_parameters_is_called_a_folder(tmp_path):
    named = tmp_path / "robot.toml"
    named.mkdir()
    for spec in (tmp_path, named):
        with pytest.raises(ParameterError, match="is a folder"):
            load_params(str(spec))
    with pytest.raises(ParameterError, match="is a folder, not a file"):
        AcrobotParams.from_file(named)
