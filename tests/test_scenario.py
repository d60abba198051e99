"""Scenario loading, overrides and validation (docs/scenario.md)."""

import math
import tomllib

import numpy as np
import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from formfly import ScenarioError, builtin_scenarios, load_scenario
from formfly.scenario import parse_override


def test_paper_scenario_in_si(paper):
    assert paper.name == "wu2010"
    assert paper.chief.a_m == pytest.approx(6877995.832)
    assert paper.chief.i_rad == pytest.approx(math.radians(97.40617))
    assert paper.guidance.omega_max_rad_s == pytest.approx(math.radians(0.8))
    assert paper.guidance.t_f_s == 1000.0
    assert np.allclose(paper.deputy.inertia_kgm2, np.diag([37.25, 18.32, 38.95]))
    assert np.allclose(paper.attitude.G, 0.02 * np.eye(3))
    assert np.allclose(paper.attitude.epsilon, 0.008)
    # q̄₀ as printed in the paper has norm 0.99997: normalized on load
    # (normalized on loading: |q̄| rounds to within ~3 u ≈ 3e-16 of 1)
    assert np.linalg.norm(paper.deputy.q0) == pytest.approx(1.0, abs=1e-15)
    assert np.allclose(
        paper.deputy.q0, np.array([0, -0.8165, -0.4082, 0.4082]) / 0.999965, atol=1e-5
    )


def test_every_shipped_scenario_loads():
    assert "wu2010" in builtin_scenarios()
    for name in builtin_scenarios():
        assert load_scenario(name).name == name


def test_load_by_path_and_dict(tmp_path, paper):
    path = tmp_path / "mine.toml"
    raw = dict(paper.raw, name="mine")
    path.write_text(tomli_w.dumps(raw))
    from_file = load_scenario(path)
    assert from_file.name == "mine" and from_file.source == str(path)
    assert from_file.chief == paper.chief
    assert load_scenario(raw).deputy.mass_kg == 200.0


def test_overrides(paper):
    scn = load_scenario("wu2010", ["guidance.N=140", "guidance.Ts_s=5", "deputy.r0_m=[1, 2, 3]"])
    assert scn.guidance.N == 140 and scn.guidance.t_f_s == 700.0
    assert np.array_equal(scn.deputy.r0_m, [1.0, 2.0, 3.0])
    assert paper.with_overrides({"attitude.G": [0.01, 0.02, 0.03]}).attitude.G[2, 2] == 0.03
    assert parse_override("name=other") == ("name", "other")
    assert load_scenario("wu2010", ["name=other"]).name == "other"


def test_defaults_are_the_papers(paper):
    minimal = {k: paper.raw[k] for k in ("chief", "target")}
    minimal["deputy"] = {k: paper.raw["deputy"][k] for k in ("r0_m", "v0_mps")}
    scn = load_scenario(minimal)
    assert scn.guidance == paper.guidance
    assert np.array_equal(scn.deputy.q0, paper.deputy.q0)
    assert np.array_equal(scn.attitude.G, paper.attitude.G)


def test_full_inertia_matrix_accepted():
    J = [[37.25, 0.5, 0.0], [0.5, 18.32, 0.0], [0.0, 0.0, 38.95]]
    assert np.array_equal(
        load_scenario("wu2010", {"deputy.inertia_kgm2": J}).deputy.inertia_kgm2, J
    )


def test_quaternion_within_tolerance_is_normalized():
    scn = load_scenario("wu2010", {"deputy.q0": [0.0, 0.0, 0.0, 1.0009]})
    assert np.array_equal(scn.deputy.q0, [0.0, 0.0, 0.0, 1.0])


BAD = [
    ("chief.foo", 1.0, "unknown key"),
    ("extra.key", 1, "unknown key"),
    ("guidance.N", 1, "greater than or equal to 2"),
    ("guidance.N", 150.5, "integer"),
    ("guidance.N", "200", "integer"),
    ("guidance.Ts_s", 0.0, "greater than 0"),
    ("guidance.a_max_mps2", -1e-3, "greater than 0"),
    ("guidance.omega_max_deg_s", 0.0, "greater than 0"),
    ("guidance.box_position_m", 0.0, "greater than 0"),
    ("guidance.box_velocity_mps", -1.0, "greater than 0"),
    ("chief.e", 1.0, "less than 1"),
    ("target.e", -0.1, "greater than or equal to 0"),
    ("chief.a_km", 6000.0, "below the Earth's surface"),
    ("target.e", 0.2, "below the Earth's surface"),
    ("chief.i_deg", 181.0, "less than or equal to 180"),
    ("deputy.mass_kg", 0.0, "greater than 0"),
    ("deputy.inertia_kgm2", [1.0, -1.0, 1.0], "positive definite"),
    ("deputy.inertia_kgm2", [1.0, 1.0, 3.0], "triangle inequality"),
    ("deputy.inertia_kgm2", [1.0, 2.0], "3 principal moments"),
    ("deputy.inertia_kgm2", [[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "symmetric"),
    ("deputy.r0_m", [1.0, 2.0], "at least 3"),
    ("deputy.v0_mps", [1.0, 2.0, 3.0, 4.0], "at most 3"),
    ("deputy.r0_m", [1.0, math.nan, 3.0], "finite"),
    ("deputy.v0_mps", [1.0, math.inf, 3.0], "finite"),
    ("guidance.a_max_mps2", math.inf, "finite"),
    ("attitude.k", math.nan, "finite"),
    ("attitude.G", [[0.02, 0.0], [0.0, 0.02]], "scalar, 3 diagonal"),
    ("attitude.epsilon", [0.1, -0.1, 0.1], "> 0"),
    ("deputy.q0", [0.0, 0.0, 0.0, 1.01], "not within 0.001 of 1"),
    ("deputy.q0", [0.0, 0.0, 1.0], "at least 4"),
    ("name", 3, "string"),
    ("guidance", 5, "dictionary"),
]


@pytest.mark.parametrize(("key", "value", "reason"), BAD)
def test_bad_values_raise_scenario_error_naming_key_and_value(key, value, reason):
    with pytest.raises(ScenarioError) as info:
        load_scenario("wu2010", {key: value})
    message = str(info.value)
    assert message.startswith(info.value.key)
    assert info.value.key.split("[")[0] in (key, key.rsplit(".", 1)[0] + ".e", key.split(".")[0])
    assert reason in message, message
    assert "\n" not in message


def test_missing_required_key(paper):
    raw = dict(paper.raw)
    raw["chief"] = {k: v for k, v in raw["chief"].items() if k != "e"}
    with pytest.raises(ScenarioError, match=r"^chief\.e = null: missing required key"):
        load_scenario(raw)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such file or shipped scenario"):
        load_scenario(tmp_path / "absent.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n[[[")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(binary)
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(tmp_path)  # a directory


# --- property tests: whatever goes in, only ScenarioError comes out ---------------------------

toml_values = st.recursive(
    st.none().map(lambda _: 0)
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=5), children, max_size=3)
    ),
    max_leaves=8,
)


def _all_keys(paper):
    keys = ["name"]
    for section, table in paper.raw.items():
        if isinstance(table, dict):
            keys += [f"{section}.{k}" for k in table]
    return keys


@given(data=st.data())
def test_random_values_raise_only_scenario_error(paper, data):
    key = data.draw(st.sampled_from([*_all_keys(paper), "guidance.bogus", "attitude"]))
    value = data.draw(toml_values)
    try:
        scn = load_scenario(paper.raw, {key: value})
    except ScenarioError as exc:
        assert "\n" not in str(exc)
        return
    # accepted: then everything is finite and physical
    assert scn.deputy.mass_kg > 0 and scn.guidance.N >= 2
    assert all(np.all(np.isfinite(v)) for v in (scn.deputy.r0_m, scn.deputy.v0_mps, scn.deputy.q0))
    assert scn.chief.perigee_radius_m > 6378.137e3


@given(st.binary(max_size=200))
def test_random_file_bytes_raise_only_scenario_error(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("blob") / "s.toml"
    path.write_bytes(blob)
    with pytest.raises(ScenarioError):
        load_scenario(path)


@given(st.dictionaries(st.text(max_size=6), toml_values, max_size=4))
def test_random_tables_raise_only_scenario_error(table):
    with pytest.raises(ScenarioError):
        load_scenario(tomllib.loads(tomli_w.dumps(table)) if _tomlable(table) else table)


def _tomlable(table):
    try:
        tomli_w.dumps(table)
        return True
    except (TypeError, ValueError):
        return False


def test_docs_list_every_scenario_key_as_the_code_validates_it():
    """docs/scenario.md's table is the one generated from the validation models (every key,
    its type and bounds, default and meaning), so it cannot drift; every key has a meaning."""
    from pathlib import Path

    from formfly.scenario import KEYS_BEGIN, KEYS_END, key_reference, key_reference_markdown

    doc = (Path(__file__).parents[1] / "docs" / "scenario.md").read_text(encoding="utf-8")
    table = doc.split(KEYS_BEGIN, 1)[1].split(KEYS_END, 1)[0].strip()
    assert table == key_reference_markdown().strip(), (
        'regenerate: python -c "from formfly.scenario import update_key_reference; '
        "update_key_reference('docs/scenario.md')\""
    )
    rows = key_reference()
    assert all(r["meaning"] for r in rows)
    keys = {r["key"] for r in rows}
    for key in ("guidance.N", "guidance.require_margins", "navigation.sensor", "montecarlo.modes"):
        assert key in keys
