"""``[[movements]]`` of scenario.toml: turn capacities read into ``Scenario.movement_params``,
merge weights into ``Scenario.movement_weights``, one-line errors naming the file and
``movements[i]``, and their part in the fingerprint."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from tests.conftest import tiny_toml
from transrl_sumo.cli import main
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.load import read_movements


def _movements(*tables: str) -> str:
    """The tiny scenario.toml with one ``[[movements]]`` table per argument (its body)."""
    return tiny_toml() + "".join(f"\n[[movements]]\n{body}\n" for body in tables)


def test_movements_are_read_into_the_scenario(make_scenario) -> None:
    scenario = load_scenario(make_scenario(_movements(
        'from = "in"\nto = "a"\ncapacity = 900.0', 'from = "b2"\nto = "out"\ncapacity = 1200')))
    assert scenario.movement_params == {("in", "a"): 900.0, ("b2", "out"): 1200.0}
    assert isinstance(scenario.movement_params["b2", "out"], float)
    assert load_scenario(make_scenario()).movement_params == {}


def test_fingerprint_follows_the_movements_only_when_there_are_some(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    plain = scenario_fingerprint(scenario)
    capped = replace(scenario, movement_params={("in", "a"): 900.0})
    assert scenario_fingerprint(capped) != plain
    assert scenario_fingerprint(replace(capped, movement_params={("in", "a"): 901.0})) != \
        scenario_fingerprint(capped)
    assert scenario_fingerprint(replace(capped, movement_params={})) == plain
    # the order of the table does not matter
    two = {("in", "a"): 900.0, ("b2", "out"): 1200.0}
    assert scenario_fingerprint(replace(scenario, movement_params=two)) == \
        scenario_fingerprint(replace(scenario, movement_params=dict(reversed(two.items()))))


def test_merge_weights_are_read_beside_the_capacities(make_scenario) -> None:
    scenario = load_scenario(make_scenario(_movements(
        'from = "in"\nto = "a"\nweight = 1.5',
        'from = "b2"\nto = "out"\ncapacity = 1200\nweight = 2')))
    assert scenario.movement_params == {("b2", "out"): 1200.0}
    assert scenario.movement_weights == {("in", "a"): 1.5, ("b2", "out"): 2.0}
    assert load_scenario(make_scenario()).movement_weights == {}


def test_fingerprint_follows_the_weights_only_when_there_are_some(make_scenario) -> None:
    scenario = load_scenario(make_scenario())
    plain = scenario_fingerprint(scenario)
    weighted = replace(scenario, movement_weights={("in", "a"): 1.5})
    assert scenario_fingerprint(weighted) != plain
    assert scenario_fingerprint(replace(weighted, movement_weights={("in", "a"): 1.6})) != \
        scenario_fingerprint(weighted)
    assert scenario_fingerprint(replace(weighted, movement_weights={})) == plain


MOVEMENT = 'from = "in"\nto = "a"\ncapacity = 900.0'


@pytest.mark.parametrize(("tables", "message"), [
    (['from = "ghost"\nto = "a"\ncapacity = 900.0'], "movements[0].from: unknown edge 'ghost'"),
    ([MOVEMENT, 'from = "in"\nto = "zz"\ncapacity = 900.0'],
     "movements[1].to: unknown edge 'zz'"),
    (['from = "in"\nto = "out"\ncapacity = 900.0'],
     "movements[0]: 'out' is not a successor of 'in' (successors: a, b1)"),
    ([MOVEMENT, 'from = "b1"\nto = "b2"\ncapacity = 10', MOVEMENT],
     "movements[2]: movement 'in' -> 'a' is already given in movements[0]"),
    (['from = "in"\nto = "a"\ncapacity = 0.0'], "movements[0].capacity must be positive, got 0.0"),
    (['from = "in"\nto = "a"\ncapacity = -5'], "movements[0].capacity must be positive, got -5"),
    (['from = "in"\nto = "a"\ncapacity = nan'], "movements[0].capacity must be finite, got nan"),
    (['from = "in"\nto = "a"\ncapacity = inf'], "movements[0].capacity must be finite, got inf"),
    (['from = "in"\nto = "a"\ncapacity = "900"'],
     "movements[0].capacity must be a number, got '900'"),
    (['from = "in"\nto = "a"\ncapacity = 90000.0'],
     "movements[0].capacity must be at most 10000 veh/h (5000 veh/h/lane x 2 lane(s) of 'in'), "
     "got 90000"),
    (['from = "in"\nto = "a"'], "movements[0]: give a capacity (veh/h) or a weight (or both)"),
    (['from = "in"\nto = "a"\nweight = 0.05'],
     "movements[0].weight must be at least 0.1, got 0.05"),
    (['from = "in"\nto = "a"\nweight = 11.0'], "movements[0].weight must be at most 10"),
    (['from = "in"\nto = "a"\nweight = "heavy"'],
     "movements[0].weight must be a number, got 'heavy'"),
    (['from = "in"\nto = "a"\ncapacity = 900.0\nlanes = 1'],
     "movements[0]: unknown key 'lanes' (allowed: capacity, from, to, weight)"),
    (['from = 3\nto = "a"\ncapacity = 900.0'], "movements[0].from must be a non-empty string"),
])
def test_bad_movements_name_file_and_entry(make_scenario, tables, message) -> None:
    directory = make_scenario(_movements(*tables))
    with pytest.raises(ScenarioError) as info:
        load_scenario(directory)
    text = str(info.value)
    assert text.startswith(str(directory / "scenario.toml")), text
    assert message in text, text
    assert "\n" not in text


def test_movements_must_be_an_array_of_tables(make_scenario) -> None:
    directory = make_scenario(tiny_toml(name='name = "tiny"\nmovements = 3'))
    with pytest.raises(ScenarioError, match=r"movements must be an array of tables "
                                            r"\(\[\[movements\]\]\)"):
        load_scenario(directory)


def test_the_parser_names_the_file_it_is_given(make_scenario) -> None:
    """What calibration.toml's reader calls: the same checks, its own file in the message."""
    network = load_scenario(make_scenario()).network
    other = Path("somewhere/calibration.toml")
    assert read_movements(other, [], network) == {}
    assert read_movements(other, [{"from": "in", "to": "b1", "capacity": 700}], network) == \
        {("in", "b1"): 700.0}
    with pytest.raises(ScenarioError) as info:
        read_movements(other, [{"from": "a", "to": "b1", "capacity": 700}], network)
    assert str(info.value).startswith(str(other))
    assert "movements[0]: 'b1' is not a successor of 'a' (successors: out)" in str(info.value)


def test_cli_reports_a_bad_movement_in_one_line(make_scenario, tmp_path: Path, capsys) -> None:
    directory = make_scenario(_movements('from = "in"\nto = "a"\ncapacity = -1.0'))
    out = tmp_path / "out"
    code = main(["solve", str(directory), "--method", "ue", "--model", "ctm", "--out",
                 str(out)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert captured.err.splitlines() == [
        f"transrl-sumo: error: {directory / 'scenario.toml'}: movements[0].capacity must be "
        "positive, got -1.0"]
    assert captured.out == ""
