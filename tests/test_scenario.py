"""Scenario files: paper-steps as docs/derivations.md defines it, and every validation error."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blindgrasp.control.rotations import rotation_about
from blindgrasp.sim.scenario import ScenarioError, load_scenario, parse_scenario


def test_paper_steps_is_as_defined():
    s = load_scenario("paper-steps")
    assert (s.name, s.keyframe, s.duration, s.gravity) == ("paper-steps", "paper", 6.0, False)
    assert [sp.t for sp in s.setpoints] == [0.0, 1.0, 4.0]
    x_m0, r0 = np.array([0.01, 0.02, 0.09]), rotation_about((1, 0, 0), 180.0)
    hold, step, turn = (sp.targets(x_m0, r0) for sp in s.setpoints)
    np.testing.assert_allclose(hold.x_d, x_m0)
    np.testing.assert_allclose(hold.r_d, r0)
    np.testing.assert_allclose(step.x_d, x_m0 + [0, 0.003, 0.003])
    np.testing.assert_allclose(turn.x_d, x_m0 + [0, 0.003, 0.003])
    np.testing.assert_allclose(turn.r_d, rotation_about((0, 0, 1), 1.0) @ r0)
    assert s.setpoint_at(0.5) is s.setpoints[0] and s.setpoint_at(4.0) is s.setpoints[2]


BASE = {"name": "x", "duration": 1.0, "setpoint": [{"t": 0.0}]}


@pytest.mark.parametrize(
    "change, field",
    [
        ({"colour": "red"}, "colour"),
        ({"duration": "long"}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"gravity": 1}, "gravity"),
        ({"gains": {"f_d": 0.0}}, "f_d"),
        ({"gains": {"K_q": 1.0}}, "gains.K_q"),
        ({"gains": {"C_t": [1.0, 2.0]}}, "gains.C_t"),
        ({"setpoint": [{"t": 0.0}, {"t": 0.0}]}, "setpoint[1].t"),
        ({"setpoint": [{"t": 1.0}, {"t": 0.5}]}, "setpoint[1].t"),
        ({"setpoint": [{"t": 0.0, "rotation_axis": [0, 0, 0]}]}, "setpoint[0].rotation_axis"),
        ({"setpoint": [{"t": 0.0, "x_offset": [0, 0]}]}, "setpoint[0].x_offset"),
        ({"setpoint": [{"t": 0.0, "x_offset": [0, 0, 1.0]}]}, "setpoint[0].x_offset[2]"),
        ({"setpoint": [{"t": 0.0, "x": [0, 0, 0], "x_offset": [0, 0, 0]}]}, "setpoint[0]"),
        ({"setpoint": [{"t": 0.0, "speed": 1}]}, "setpoint[0].speed"),
        ({"setpoint": [{"x_offset": [0, 0, 0]}]}, "setpoint[0].t"),
        ({"setpoint": [{"t": 0.0, "rotation_deg": float("nan")}]}, "setpoint[0].rotation_deg"),
    ],
)
def test_bad_fields_are_named(change, field):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({**BASE, **change}, "my.toml")
    assert field in str(err.value)
    assert str(err.value).startswith("my.toml")


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file.*paper-steps"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match="bad.toml: not valid TOML"):
        load_scenario(bad)


def test_file_round_trip(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        'name = "mine"\nduration = 2.0\n[gains]\nf_d = 1.5\nK_X = [3.0, 3.0, 3.0]\n'
        "[[setpoint]]\nt = 0.0\nx = [0.01, 0.02, 0.09]\n"
    )
    s = load_scenario(str(path))
    assert s.gains.f_d == 1.5 and list(s.gains.K_X) == [3.0, 3.0, 3.0]
    np.testing.assert_allclose(s.setpoints[0].targets(np.zeros(3), np.eye(3)).x_d, [0.01, 0.02, 0.09])


values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 5),
    st.floats(allow_nan=True),
    st.text(max_size=3),
    st.lists(st.floats(-1, 1), max_size=4),
)
keys = st.sampled_from(["name", "duration", "gravity", "keyframe", "gains", "setpoint", "t", "x_offset", "f_d", "bad"])


@settings(max_examples=300, deadline=None)
@given(
    st.dictionaries(
        keys,
        st.one_of(values, st.lists(st.dictionaries(keys, values), max_size=3), st.dictionaries(keys, values)),
        max_size=6,
    )
)
def test_loader_never_fails_other_than_cleanly(data):
    try:
        parse_scenario(data, "fuzz.toml")
    except ScenarioError as exc:
        assert str(exc).startswith("fuzz.toml")
