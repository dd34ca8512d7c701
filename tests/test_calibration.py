"""``transrl-sumo calibrate`` on a tiny network with an unsignalised merge and a signal.

The network (built in the test by the project's netconvert path): ``major`` and ``minor``
(yielding) merge at the priority junction M into ``mid``, which meets ``side`` at the signal S
(netconvert's static program, 90 s cycle) towards ``east`` and ``north``; ``f_*`` feed
``major``, ``minor`` and ``side``; every edge has one lane. The calibrated movement capacities
are checked against an independent count: the ``sumo`` binary with a saturating ``<flow>``
from the feeder (or from ``major``), E1 loops at the stop line of the movement's lanes and a
fixed window of whole signal cycles.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tests.conftest import worker_pids
from transrl_sumo.calibration import CalibrationConfig, plan_calibration, run_calibration
from transrl_sumo.cli import main
from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario import calibration_file as calibration_module
from transrl_sumo.scenario import load_scenario
from transrl_sumo.scenario.calibration_file import CALIBRATION_FILE
from transrl_sumo.scenario.fingerprint import scenario_fingerprint
from transrl_sumo.scenario.ue_baseline import source_digest
from transrl_sumo.sumo_home import sumo_binary

NODES = """<nodes>
  <node id="fw" x="-300" y="0" type="priority"/>
  <node id="w" x="0" y="0" type="priority"/>
  <node id="fs" x="200" y="-550" type="priority"/>
  <node id="s0" x="200" y="-250" type="priority"/>
  <node id="M" x="300" y="0" type="priority"/>
  <node id="S" x="700" y="0" type="traffic_light"/>
  <node id="e" x="1000" y="0" type="priority"/>
  <node id="n" x="700" y="300" type="priority"/>
  <node id="fq" x="700" y="-600" type="priority"/>
  <node id="q" x="700" y="-300" type="priority"/>
</nodes>
"""
EDGES = """<edges>
  <edge id="f_major" from="fw" to="w" numLanes="1" speed="15" priority="3"/>
  <edge id="major" from="w" to="M" numLanes="1" speed="15" priority="3"/>
  <edge id="f_minor" from="fs" to="s0" numLanes="1" speed="15" priority="1"/>
  <edge id="minor" from="s0" to="M" numLanes="1" speed="15" priority="1"/>
  <edge id="mid" from="M" to="S" numLanes="1" speed="15" priority="3"/>
  <edge id="f_side" from="fq" to="q" numLanes="1" speed="15" priority="2"/>
  <edge id="side" from="q" to="S" numLanes="1" speed="15" priority="2"/>
  <edge id="east" from="S" to="e" numLanes="1" speed="15" priority="3"/>
  <edge id="north" from="S" to="n" numLanes="1" speed="15" priority="2"/>
</edges>
"""
PATHS = {"A": ["f_major", "major", "mid", "east"], "B": ["f_minor", "minor", "mid", "north"],
         "C": ["f_side", "side", "east"], "D": ["f_side", "side", "north"]}
SCENARIO = 'name = "merge-signal"\n\n[timing]\ninterval = 300\nintervals = 2\nclearance = 600\n' \
    + "".join(f'\n[[od]]\nid = "{od}"\norigin = "{p[0]}"\ndestination = "{p[-1]}"\n'
              f'demand = [300.0, 300.0]\npaths = [{p!r}]\n'.replace("'", '"')
              for od, p in PATHS.items())
#: The movements the calibration must find limited by the junction: the yielding minor road
#: at the merge and every movement at the signal; not the straight ones (major -> mid and
#: the feeders') that carry what a free lane carries.
LIMITED = {("minor", "mid"), ("mid", "east"), ("mid", "north"), ("side", "east"),
           ("side", "north")}
#: Route of the independent probe of each movement (from a feeder: not the calibration's).
FEED = {("minor", "mid"): ["f_minor", "minor", "mid"], ("mid", "east"): ["major", "mid", "east"],
        ("mid", "north"): ["major", "mid", "north"], ("side", "east"): ["f_side", "side", "east"],
        ("side", "north"): ["f_side", "side", "north"]}
CYCLE = 90  # s, netconvert's default program at S (checked below)
SEEDS = (1, 2)


def write_network(directory: Path, scenario: str = SCENARIO) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "net.nod.xml").write_text(NODES)
    (directory / "net.edg.xml").write_text(EDGES)
    (directory / "scenario.toml").write_text(scenario)
    return directory


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The scenario directory, calibrated (calibration.toml beside scenario.toml)."""
    directory = write_network(tmp_path_factory.mktemp("calibration") / "merge-signal")
    plan = plan_calibration(directory, CalibrationConfig(seeds=SEEDS, workers=1))
    assert plan.out == directory / CALIBRATION_FILE
    report = run_calibration(plan)
    assert report.file == plan.out
    return directory, tomllib.loads(plan.out.read_text())


def independent_discharge(net_file: Path, route: list[str], seed: int, start: int = 3 * CYCLE,
                          window: int = 6 * CYCLE) -> float:
    """veh/h leaving ``route[-2]`` for ``route[-1]``: E1 loops 1 m before the stop line on
    the lanes connecting them, a 3600 veh/h flow per departure lane on ``route``, counted
    over ``[start, start + window)`` (whole cycles from 0)."""
    import sumolib

    net = sumolib.net.readNet(str(net_file))
    i, j = net.getEdge(route[-2]), net.getEdge(route[-1])
    lanes = sorted({c.getFromLane().getIndex() for c in i.getOutgoing()[j]})
    work = net_file.parent / f"probe_{route[-2]}_{route[-1]}_{seed}"
    work.mkdir(exist_ok=True)
    loops = "\n".join(
        f'  <inductionLoop id="d{k}" lane="{i.getID()}_{k}" '
        f'pos="{i.getLanes()[k].getLength() - 1.0:.2f}" period="{CYCLE}" file="e1.xml"/>'
        for k in lanes)
    (work / "det.add.xml").write_text(f"<additional>\n{loops}\n</additional>\n")
    demand = 3600 * net.getEdge(route[0]).getLaneNumber()
    (work / "r.rou.xml").write_text(
        f'<routes>\n  <route id="r" edges="{" ".join(route)}"/>\n'
        f'  <flow id="f" route="r" begin="0" end="{start + window}" vehsPerHour="{demand}" '
        'departLane="best" departSpeed="max"/>\n</routes>\n')
    subprocess.run([sumo_binary("sumo"), "-n", str(net_file), "-r", "r.rou.xml",
                    "-a", "det.add.xml", "--begin", "0", "--end", str(start + window),
                    "--step-length", "1", "--seed", str(seed), "--time-to-teleport", "-1",
                    "--no-step-log", "true", "--no-warnings", "true"],
                   cwd=work, check=True, capture_output=True)
    count = sum(int(e.get("nVehContrib")) for e in ET.parse(work / "e1.xml").iter("interval")
                if start <= float(e.get("begin")) < start + window)
    return count * 3600.0 / window


def test_movement_capacities_match_an_independent_stop_line_count(calibrated) -> None:
    directory, data = calibrated
    written = {(m["from"], m["to"]): m["capacity"] for m in data["movements"]}
    assert set(written) == LIMITED
    net_file = load_scenario(directory).network.net_file
    import sumolib

    programs = sumolib.net.readNet(str(net_file), withPrograms=True).getTLS("S").getPrograms()
    assert sum(p.duration for p in programs["0"].getPhases()) == CYCLE
    for movement, capacity in sorted(written.items()):
        counted = independent_discharge(net_file, FEED[movement], seed=3)
        assert capacity == pytest.approx(counted, rel=0.05), movement
    # the signal splits its cycle: every movement there passes well under a free lane
    assert all(written[m] < 1000 for m in LIMITED if m[0] in ("mid", "side"))
    assert 1200 < written[("minor", "mid")] < 1600  # the yield line, below a free lane


def test_link_values_follow_the_rules(calibrated) -> None:
    directory, data = calibrated
    links, movements = data["links"], {(m["from"], m["to"]): m["capacity"]
                                       for m in data["movements"]}
    # no link capacity: where the junction limits every movement of a link (mid, side), the
    # limit is in its movements, at the node; elsewhere the link passes what its probes pushed
    assert {("mid", "east"), ("mid", "north"), ("side", "east"), ("side", "north")} <= set(
        movements)
    assert all("capacity" not in values for values in links.values())
    # free-flow speed: below the 15 m/s limit (dawdling); on the signal approach 'side', whose
    # turns share their phases, the CTM times the signal, so the seconds stood at red are not
    # in its speed, while braking and starting are (11.3 m/s; below 10 with the red time in)
    assert set(links) == {e for p in PATHS.values() for e in p}
    for link, values in links.items():
        assert 1.0 <= values["free_flow_speed"] <= 15.0, link
    for link in ("f_major", "f_minor", "f_side", "east", "north"):
        assert links[link]["free_flow_speed"] > 12.5, link
    assert 10.0 < links["side"]["free_flow_speed"] < 12.5
    assert data["calibration"]["seeds"] == list(SEEDS)


def test_calibration_is_loaded_and_explicit_values_win(calibrated, tmp_path: Path) -> None:
    directory, data = calibrated
    scenario = load_scenario(directory)
    assert scenario.calibration_file == directory / CALIBRATION_FILE
    assert scenario.link_params["mid"].capacity is None  # not calibrated: the default stays
    assert scenario.link_params["mid"].free_flow_speed == data["links"]["mid"]["free_flow_speed"]
    assert scenario.link_params["f_major"].free_flow_speed == \
        data["links"]["f_major"]["free_flow_speed"]
    assert dict(scenario.movement_params) == {(m["from"], m["to"]): m["capacity"]
                                              for m in data["movements"]}

    explicit = write_network(tmp_path / "explicit", SCENARIO + (
        '\n[links.mid]\ncapacity = 1000.0\n\n[[movements]]\nfrom = "mid"\nto = "east"\n'
        'capacity = 700.0\n'))
    shutil.copy(directory / CALIBRATION_FILE, explicit / CALIBRATION_FILE)
    mine = load_scenario(explicit)
    assert mine.link_params["mid"].capacity == 1000.0  # scenario.toml wins, per field
    assert mine.link_params["mid"].free_flow_speed == data["links"]["mid"]["free_flow_speed"]
    assert mine.movement_params[("mid", "east")] == 700.0
    assert mine.movement_params[("side", "north")] == scenario.movement_params[
        ("side", "north")]

    # the file enters the fingerprint; without one the key is what it was
    with_file = scenario_fingerprint(mine)
    assert scenario_fingerprint(load_scenario(explicit)) == with_file
    (explicit / CALIBRATION_FILE).unlink()
    plain = load_scenario(explicit)
    assert plain.calibration_file is None and plain.link_params["mid"].free_flow_speed is None
    assert scenario_fingerprint(plain) != with_file
    bare = write_network(tmp_path / "bare")  # no calibration, no movements: the old recipe,
    untimed = load_scenario(bare)  # but for its signal, which the CTM times (a model part)
    assert untimed.network.signals
    assert scenario_fingerprint(untimed) != source_digest(bare / "scenario.toml")
    untimed = dataclasses.replace(untimed, network=dataclasses.replace(untimed.network,
                                                                      signals={}))
    assert scenario_fingerprint(untimed) == source_digest(bare / "scenario.toml")


def test_read_only_scenario_calibration_lives_in_the_cache(calibrated, tmp_path: Path,
                                                           monkeypatch) -> None:
    directory, _ = calibrated
    copy = write_network(tmp_path / "readonly")

    def refuse(path: Path, label: str) -> Path:
        from transrl_sumo.errors import UsageError

        raise UsageError(f"{label}: cannot write there")

    monkeypatch.setattr(calibration_module, "writable_directory", refuse)
    target = plan_calibration(copy, CalibrationConfig(workers=1)).out
    assert target.name == CALIBRATION_FILE and copy not in target.parents
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(directory / CALIBRATION_FILE, target)
    scenario = load_scenario(copy)
    assert scenario.calibration_file == target
    assert scenario.link_params["mid"].free_flow_speed is not None


def children() -> dict[int, str]:
    """This process's child processes: pid -> command line."""
    found = {}
    for pid in (p for p in os.listdir("/proc") if p.isdigit()):
        try:
            parent = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, ValueError):  # ended meanwhile
            continue
        if parent == os.getpid():
            found[int(pid)] = command
    return found


def assert_no_new_processes(before: tuple[dict[int, str], set[int]]) -> None:
    """No worker (grandchild) and no forkserver (child) beyond those of ``before``
    (``children()``, ``set(worker_pids())``); multiprocessing's resource tracker may stay
    (it is shared by every pool of the process and exits with it)."""
    assert set(worker_pids()) <= before[1], "a calibration worker outlived the calibration"
    new = {pid: command for pid, command in children().items() if pid not in before[0]}
    assert all("resource_tracker" in command for command in new.values()), new


def test_same_seeds_give_the_same_file(tmp_path: Path) -> None:
    """... whatever the workers; and a pool leaves no process behind once calibrate returns."""
    directory = write_network(tmp_path / "det")
    quick = {"seeds": (7,), "window": 90.0, "light_span": 120.0}
    texts = []
    before = children(), set(worker_pids())
    for workers, name in ((1, "a.toml"), (2, "b.toml")):
        plan = plan_calibration(directory, CalibrationConfig(workers=workers, **quick),
                                tmp_path / name)
        texts.append(run_calibration(plan).file.read_text())
        assert_no_new_processes(before)
    assert texts[0] == texts[1]
    assert "[[movements]]" in texts[0] and "seeds = [7]" in texts[0]


def test_an_interrupted_calibration_leaves_no_process_and_no_file(make_scenario,
                                                                  tmp_path: Path) -> None:
    """Ctrl-C (here: in the progress callback after the first run) while a pool runs: the runs
    not started are cancelled, the pool and its forkserver stop, nothing is written."""
    directory = make_scenario(name="tiny-stop")
    plan = plan_calibration(directory, CalibrationConfig(workers=2, seeds=(7,), window=60.0,
                                                         light_span=60.0), tmp_path / "c.toml")
    calls = []

    def interrupt(done: int) -> None:
        calls.append(done)
        raise KeyboardInterrupt

    before = children(), set(worker_pids())
    with pytest.raises(KeyboardInterrupt):
        run_calibration(plan, progress=interrupt)
    assert calls == [1] and plan.runs > 3  # interrupted after the first of the runs
    assert not plan.out.exists()
    assert_no_new_processes(before)


def test_an_invalid_calibration_file_does_not_block_calibrate(make_scenario, capsys) -> None:
    """calibrate measures anew, so it loads the scenario without the old calibration.toml and
    replaces it (atomically); every other loader still refuses the old file in one line."""
    directory = make_scenario(name="tiny-copy")
    broken = '[links.nowhere]\ncapacity = 1.0\n'
    (directory / CALIBRATION_FILE).write_text(broken)
    with pytest.raises(ScenarioError, match="links.nowhere: unknown edge 'nowhere'"):
        load_scenario(directory)
    assert main(["calibrate", str(directory), "--seeds", "7", "--window", "60",
                 "--light-span", "60", "--workers", "1"]) == 0
    assert f"wrote {directory / CALIBRATION_FILE}" in capsys.readouterr().out
    data = tomllib.loads((directory / CALIBRATION_FILE).read_text())
    assert data["calibration"]["network"] == "tiny" and "nowhere" not in data["links"]
    scenario = load_scenario(directory)  # the new file is valid and loaded
    assert scenario.calibration_file == directory / CALIBRATION_FILE
    assert scenario.link_params["b1"].free_flow_speed == data["links"]["b1"]["free_flow_speed"]
    assert scenario.link_params["a"].capacity == 1800.0  # scenario.toml's own value
    assert sorted(p.name for p in directory.iterdir() if p.name.startswith(".")) == []


@pytest.mark.parametrize("args,message", [
    (["nowhere"], "unknown network 'nowhere'"),
    (["{dir}", "--out", "{dir}"], "--out {dir}: is a directory, not a file"),
    (["{dir}", "--out", "{dir}/missing/c.toml"], "directory {dir}/missing does not exist"),
    (["{dir}", "--seeds", "1", "1"], "--seeds must be distinct seeds, got [1, 1]"),
    (["{dir}", "--seeds", "-3"], "--seeds must be seeds in [0, 2147483647], got -3"),
    (["{dir}", "--window", "5"], "--window must be a finite number in [60, 7200]"),
])
def test_bad_input_is_one_line(args, message, tmp_path: Path, capsys) -> None:
    directory = write_network(tmp_path / "bad")
    argv = ["calibrate", *(a.format(dir=directory) for a in args)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("transrl-sumo: error: ")
    assert message.format(dir=directory) in err
    assert not (directory / CALIBRATION_FILE).exists()


@pytest.mark.parametrize("text,problem", [
    ('[links.nowhere]\ncapacity = 1.0\n', "links.nowhere: unknown edge 'nowhere'"),
    ('[links.mid]\ncapacity = 9000.0\n', "links.mid.capacity must be at most 5000"),
    ('[links.mid]\nspeed = 3.0\n', "links.mid: unknown key 'speed'"),
    ('[[movements]]\nfrom = "mid"\nto = "east"\ncapacity = -1.0\n',
     "movements[0].capacity must be positive"),
    ('[[movements]]\nfrom = "mid"\nto = "major"\ncapacity = 10.0\n',
     "'major' is not a successor of 'mid'"),
    ('[other]\nx = 1\n', "unknown key 'other'"),
])
def test_bad_calibration_file_is_one_line(text, problem, tmp_path: Path) -> None:
    directory = write_network(tmp_path / "badfile")
    (directory / CALIBRATION_FILE).write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(directory)
    assert str(error.value).startswith(f"{directory / CALIBRATION_FILE}: ")
    assert problem in str(error.value) and "\n" not in str(error.value)
