"""Sweeps: the study file and its validation, cell ids, results.csv rows, resumability, the local and Ray backends."""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import pytest

import sim.sweep as sweep
from sim.cell import complete_metrics, write_metrics
from sim.study import Cell, FaultSet, StudyError, WorldSource, grid, load_study, study_from_dict
from sim.sweep_report import (
    COLUMNS,
    REQUIRED_COLUMNS,
    TIMING_COLUMNS,
    chart_axis,
    csv_text,
    error_row,
    result_row,
    summary_rows,
    write_chart,
)

#: Two small worlds that plan in milliseconds and simulate in about a second each.
TINY = {"name": "tiny", "bounds": [0, 0, 6, 4], "obstacles": [{"id": "box", "box": {"center": [3, 2], "size": [1, 1]}}],
        "robots": [{"id": "r1", "start": [1, 1], "goal": [5, 3]}, {"id": "r2", "start": [5, 1], "goal": [1, 3]}]}
OPEN = {"name": "open", "bounds": [0, 0, 6, 4], "obstacles": [],
        "robots": [{"id": "r1", "start": [1, 1], "goal": [5, 1]}, {"id": "r2", "start": [5, 3], "goal": [1, 3]}]}
#: Valid, but its fleet cannot be planned: the robots start 0.65 m apart, closer than the allowed 0.7 m.
CRAMPED = {"name": "cramped", "bounds": [0, 0, 6, 4], "obstacles": [],
           "robots": [{"id": "r1", "start": [1, 1], "goal": [5, 1]}, {"id": "r2", "start": [1.65, 1], "goal": [5, 3]}]}
#: Valid and plannable, but 2 s of simulated time is too short to arrive: verdict fail.
HURRIED = {**OPEN, "name": "hurried", "sim": {"time_limit_s": 2.0}}

TINY_IDS = [f"{w}__{a}__adg__none__seed{s}" for w in ("open", "tiny") for a in ("oca", "vg") for s in (0, 1)]


def write(folder: Path, name: str, data) -> Path:
    path = folder / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def tiny_study(folder: Path, extra: str = "") -> Path:
    """2 worlds x 2 algorithms x 2 seeds; a small start noise so the seeds differ."""
    write(folder, "tiny.json", TINY)
    write(folder, "open.json", OPEN)
    return write(folder, "tiny.yaml", "name: tiny\nworlds: [tiny.json, open.json]\nalgorithms: [vg, oca]\n"
                                      "seeds: [0, 1]\nsim: {start_position_noise: 0.01}\n" + extra)


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


# ----------------------------------------------------------------------------------------------------------------
# The study file and its grid (no physics)


def test_grid_is_the_product_with_ids_from_parameters(tmp_path):
    study = load_study(tiny_study(tmp_path))
    cells = grid(study)
    assert [c.id for c in cells] == TINY_IDS
    assert (study.algorithms, study.executions, study.seeds) == (("vg", "oca"), ("adg",), (0, 1))
    assert [c.faults.label for c in cells] == ["none"] * 8
    assert cells[0].parameters() == {
        "cell": "open__oca__adg__none__seed0", "world": "open", "family": "open",
        "world_file": str((tmp_path / "open.json").resolve()), "scenario": None, "world_seed": None,
        "algorithm": "oca", "execution": "adg", "faults": "none", "seed": 0, "robots": 2,
        "sim": {"start_position_noise": 0.01}}
    assert [c.id for c in grid(load_study(tmp_path / "tiny.yaml"))] == TINY_IDS  # stable


def test_json_study_defaults_and_globs(tmp_path):
    (tmp_path / "w").mkdir()
    write(tmp_path / "w", "a.json", {**OPEN, "name": "a"})
    write(tmp_path / "w", "b.json", {**OPEN, "name": "b"})
    study = load_study(write(tmp_path, "s.json", json.dumps({"worlds": ["w/*.json"]})))
    assert study.name == "s"
    assert [c.id for c in grid(study)] == ["a__oca__adg__none__seed0", "b__oca__adg__none__seed0"]
    assert study.video is False and dict(study.sim) == {}


def test_generated_fleets_faults_and_executions(tmp_path):
    study = study_from_dict({"name": "g", "worlds": [{"scenario": "warehouse", "robots": [2, 3], "seeds": [0, 1]}],
                             "executions": ["adg", "open"], "faults": ["none", "random:2", "r00:stall:1:2"]},
                            source="g.yaml")
    cells = grid(study)
    assert len(cells) == 4 * 2 * 3
    assert {c.world.name for c in cells} == {"warehouse-2-seed0", "warehouse-2-seed1", "warehouse-3-seed0",
                                             "warehouse-3-seed1"}
    assert {c.world.family for c in cells} == {"warehouse"}
    assert [c.id for c in cells[:6]] == [
        "warehouse-2-seed0__oca__adg__faults-e31cc09a__seed0", "warehouse-2-seed0__oca__adg__none__seed0",
        "warehouse-2-seed0__oca__adg__random2__seed0", "warehouse-2-seed0__oca__open__faults-e31cc09a__seed0",
        "warehouse-2-seed0__oca__open__none__seed0", "warehouse-2-seed0__oca__open__random2__seed0"]
    faults = {c.faults.label: c.faults for c in cells}
    assert faults["random:2"] == FaultSet("random:2", random=2)
    assert faults["r00:stall:1:2"].specs == ("r00:stall:1:2",)
    world = WorldSource("warehouse-3-seed1", scenario="warehouse", robots=3, seed=1).load()
    assert (world.name, len(world.robots)) == ("warehouse-3-seed1", 3)


def test_video_first_marks_the_first_cell_of_each_world_and_algorithm(tmp_path):
    study = load_study(tiny_study(tmp_path, "video: first\n"))
    assert [c.id for c in grid(study) if c.video] == [
        "open__oca__adg__none__seed0", "open__vg__adg__none__seed0",
        "tiny__oca__adg__none__seed0", "tiny__vg__adg__none__seed0"]


BAD_STUDIES = [
    ("unknown key", "worlds: [tiny.json]\nseed: [0]\n",
     "(top level): unknown field 'seed' (allowed: name, worlds, algorithms, executions, faults, seeds, sim, video)"),
    ("no worlds", "name: x\n", "s.yaml: worlds: missing"),
    ("empty worlds", "worlds: []\n", "s.yaml: worlds: must be a non-empty list, got []"),
    ("bad algorithm", "worlds: [tiny.json]\nalgorithms: [oca, dijkstra]\n",
     "s.yaml: algorithms[1]: must be one of vg, ca, oca, got 'dijkstra'"),
    ("bad execution", "worlds: [tiny.json]\nexecutions: [fast]\n",
     "s.yaml: executions[0]: must be one of adg, open, got 'fast'"),
    ("twice", "worlds: [tiny.json]\nalgorithms: [vg, vg]\n", "s.yaml: algorithms[1]: 'vg' is listed twice"),
    ("bad seed", "worlds: [tiny.json]\nseeds: [0, -1]\n", "s.yaml: seeds[1]: must be an integer >= 0, got -1"),
    ("seed not a number", "worlds: [tiny.json]\nseeds: [a]\n", "s.yaml: seeds[0]: must be an integer >= 0, got 'a'"),
    ("missing world file", "worlds: [tiny.json, missing.json]\n", "s.yaml: worlds[1]: "),
    ("glob matching nothing", "worlds: ['nothing/*.json']\n", "s.yaml: worlds[0]: 'nothing/*.json' matches no file"),
    ("invalid world", "worlds: [bad.json]\n", "s.yaml: worlds[0]: "),
    ("same world twice", "worlds: [tiny.json, tiny.json]\n", "s.yaml: worlds: two worlds are named 'tiny'"),
    ("world not a string", "worlds: [3]\n", "s.yaml: worlds[0]: must be a world file, a glob or a generated fleet"),
    ("fleet key", "worlds: [{scenario: warehouse, robot: [2]}]\n",
     "s.yaml: worlds[0]: unknown field 'robot' (allowed: scenario, robots, seeds)"),
    ("fleet scenario", "worlds: [{scenario: maze, robots: [2]}]\n",
     "s.yaml: worlds[0].scenario: must be one of warehouse, got 'maze'"),
    ("fleet robots", "worlds: [{scenario: warehouse}]\n", "s.yaml: worlds[0].robots: missing"),
    ("fleet size", "worlds: [{scenario: warehouse, robots: [0]}]\n",
     "s.yaml: worlds[0].robots[0]: must be an integer >= 1, got 0"),
    ("sim value", "worlds: [tiny.json]\nsim: {fps: -1}\n", "s.yaml: sim.fps: must be an integer > 0, got -1"),
    ("sim key", "worlds: [tiny.json]\nsim: {speed: 2}\n", "s.yaml: sim.speed: unknown field"),
    ("sim execution", "worlds: [tiny.json]\nsim: {execution: open}\n",
     "s.yaml: sim.execution: set it with the study's executions key"),
    ("sim faults", "worlds: [tiny.json]\nsim: {faults: []}\n",
     "s.yaml: sim.faults: set it with the study's faults key"),
    ("fault syntax", "worlds: [tiny.json]\nfaults: ['r1:stall:4']\n",
     "s.yaml: faults[0]: 'r1:stall:4': expected ROBOT:KIND:START_S:DURATION_S[:VALUE] with KIND one of stall, slow"),
    ("fault value", "worlds: [tiny.json]\nfaults: [['r1:slow:1:2:3']]\n",
     "s.yaml: faults[0]: 'r1:slow:1:2:3': VALUE 3.0 is out of range for slow (0 < VALUE <= 1)"),
    ("fault robot", "worlds: [tiny.json]\nfaults: ['zz:stall:1:2']\n",
     "s.yaml: faults[0][0]: unknown robot 'zz' (the fleet: r1, r2) in world 'tiny'"),
    ("random count", "worlds: [tiny.json]\nfaults: ['random:0']\n",
     "s.yaml: faults[0]: random:N needs an integer N >= 1, got 'random:0'"),
    ("video", "worlds: [tiny.json]\nvideo: true\n", "s.yaml: video: must be false or first, got True"),
    ("name", "name: ''\nworlds: [tiny.json]\n", "s.yaml: name: must be a non-empty string, got ''"),
    ("yaml syntax", "worlds: [tiny.json\n", "s.yaml: not valid YAML: line"),
    ("not a mapping", "- tiny.json\n", "s.yaml: the top level must be a mapping, got list"),
]


@pytest.mark.parametrize("text, message", [(t, m) for _, t, m in BAD_STUDIES], ids=[c for c, _, _ in BAD_STUDIES])
def test_every_bad_study_gets_its_message_and_exit_2(tmp_path, capsys, text, message):
    write(tmp_path, "tiny.json", TINY)
    write(tmp_path, "bad.json", {**TINY, "robots": [{"id": "r1", "start": [3, 2], "goal": [5, 3]}]})
    study = write(tmp_path, "s.yaml", text)
    assert sweep.main([str(study), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {study}: ") and message in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_missing_and_invalid_world_files_are_named(tmp_path, capsys):
    write(tmp_path, "tiny.json", TINY)
    write(tmp_path, "bad.json", {**TINY, "robots": [{"id": "r1", "start": [3, 2], "goal": [5, 3]}]})
    missing = f"worlds[1]: {tmp_path / 'missing.json'}: world file not found"
    for text, tail in (("worlds: [tiny.json, missing.json]\n", missing),
                       ("worlds: [bad.json]\n", f"worlds[0]: {tmp_path / 'bad.json'}: robots[0] (id 'r1').start: "
                                                f"[3, 2] is inside obstacle 'box'")):
        study = write(tmp_path, "s.yaml", text)
        assert sweep.main([str(study)]) == 2
        assert capsys.readouterr().err == f"error: {study}: {tail}\n"


def test_bad_study_files_and_options_exit_2(tmp_path, capsys):
    assert sweep.main([str(tmp_path / "none.yaml")]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'none.yaml'}: file not found\n"
    assert sweep.main([str(write(tmp_path, "s.txt", "worlds: []"))]) == 2
    assert "a study is a .yaml, .yml, .json file" in capsys.readouterr().err
    assert sweep.main([str(write(tmp_path, "s.json", "{"))]) == 2
    assert "not valid JSON: line 1 column 2" in capsys.readouterr().err
    study = tiny_study(tmp_path)
    assert sweep.main([str(study), "--jobs", "0"]) == 2
    assert capsys.readouterr().err == "error: --jobs: must be at least 1, got 0\n"
    assert sweep.main([str(study), "--address", "auto"]) == 2
    assert capsys.readouterr().err == "error: --address: only with --backend ray\n"
    assert sweep.main([str(study), "--backend", "spark"]) == 2


def test_ray_backend_without_ray_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert sweep.main([str(tiny_study(tmp_path)), "--backend", "ray", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == 'error: the ray backend needs Ray: pip install -e ".[ray]"\n'


def test_help_lists_every_flag(capsys):
    assert sweep.main(["--help"]) == 0
    text = capsys.readouterr().out
    for flag in ("--out", "--backend", "--jobs", "--address", "--force"):
        assert flag in text


# ----------------------------------------------------------------------------------------------------------------
# Rows, table and chart from hand-made metrics (no physics)


def fake_metrics(cell: Cell, *, arrivals=(4.0, 6.5), passed=True, contacts=(0, 0)) -> dict:
    return {
        "world": cell.world.name, "algorithm": cell.algorithm, "sim_time_s": 7.0, "wall_time_s": 0.5,
        "real_time_factor": 14.0, "contacts": {"robot_obstacle": contacts[0], "robot_robot": contacts[1], "events": []},
        "robots": [{"id": f"r{k}", "reached": a is not None, "arrival_time_s": a, "planned_arrival_time_s": 4.0,
                    "max_arrival_deviation_s": 0.1 * (k + 1), "min_clearance_m": 0.3 - 0.1 * k,
                    "distance_travelled_m": 4.0} for k, a in enumerate(arrivals)],
        "cell": cell.parameters(), "passed": passed, "failures": [] if passed else ["robot r1 did not reach its goal"],
        "injected_faults": [], "video": None,
        "plan": {"makespan_s": 6.0, "sum_of_travel_times_s": 10.0, "total_time_s": 0.25},
        "paths": {"build_time_s": 0.004, "robots": [
            {"id": "r0", "length_m": 4.0, "optimal_length_m": 4.0, "obstacles_considered": 1,
             "planning_time_s": 0.001, "fell_back": False},
            {"id": "r1", "length_m": 5.5, "optimal_length_m": 5.0, "obstacles_considered": 2,
             "planning_time_s": 0.002, "fell_back": True}]},
        "cell_wall_time_s": 0.9,
    }


def a_cell(world="w", robots=2, faults=None, seed=0, sim=()) -> Cell:
    return Cell(WorldSource(world, path=f"/{world}.json", robots=robots), "oca", "adg", faults or FaultSet("none"),
                seed, sim)


def test_row_from_metrics_uses_the_simulated_arrivals():
    row = result_row(fake_metrics(a_cell()))
    assert list(row) == list(COLUMNS) and list(COLUMNS[:len(REQUIRED_COLUMNS)]) == list(REQUIRED_COLUMNS)
    assert {k: row[k] for k in ("cell", "verdict", "reached", "makespan_s", "sum_of_costs_s", "min_clearance_m",
                                "max_arrival_deviation_s", "plan_time_s", "sim_time_s", "wall_time_s",
                                "planned_makespan_s", "path_length_m", "optimal_length_m", "length_ratio_max",
                                "obstacles_considered", "path_time_s", "fell_back", "error")} == {
        "cell": "w__oca__adg__none__seed0", "verdict": "pass", "reached": 2, "makespan_s": 6.5,
        "sum_of_costs_s": 10.5, "min_clearance_m": 0.2, "max_arrival_deviation_s": 0.2, "plan_time_s": 0.25,
        "sim_time_s": 7.0, "wall_time_s": 0.9, "planned_makespan_s": 6.0, "path_length_m": 9.5,
        "optimal_length_m": 9.0, "length_ratio_max": 1.1, "obstacles_considered": 1.5, "path_time_s": 0.007,
        "fell_back": 1, "error": None}
    late = result_row(fake_metrics(a_cell(), arrivals=(4.0, None), passed=False, contacts=(1, 2)))
    assert (late["verdict"], late["reached"], late["makespan_s"], late["sum_of_costs_s"]) == ("fail", 1, None, None)
    assert (late["robot_obstacle_contacts"], late["robot_robot_contacts"]) == (1, 2)
    assert late["failures"] == "robot r1 did not reach its goal"


def test_csv_rows_are_in_cell_id_order_with_empty_missing_fields():
    cells = [a_cell("b"), a_cell("a", seed=1), a_cell("a")]
    rows = [result_row(fake_metrics(cells[0])), error_row(cells[1].parameters(), "PlanningError: no path"),
            result_row(fake_metrics(cells[2]))]
    lines = csv_text(rows).splitlines()
    assert lines[0] == ",".join(COLUMNS)
    assert [line.split(",")[0] for line in lines[1:]] == [
        "a__oca__adg__none__seed0", "a__oca__adg__none__seed1", "b__oca__adg__none__seed0"]
    assert lines[2].startswith("a__oca__adg__none__seed1,a,oca,adg,none,1,2,error,,,,,,,,,,,PlanningError: no path,a,")


def test_summary_groups_world_algorithm_execution():
    rows = [result_row(fake_metrics(a_cell(seed=0))), result_row(fake_metrics(a_cell(seed=1), arrivals=(4.0, 8.5),
                                                                                contacts=(1, 0), passed=False)),
            error_row(a_cell(seed=2).parameters(), "boom")]
    (entry,) = summary_rows(rows)
    assert entry == {"world": "w", "algorithm": "oca", "execution": "adg", "cells": 3, "passed": 1, "errors": 1,
                     "pass_rate": 1 / 3, "contacts": 1, "makespan_mean_s": 7.5, "makespan_worst_s": 8.5,
                     "wall_time_s": 1.8}
    assert "w      oca  adg       3     1    33%       1         1            7.5        8.5       1.8" in \
        sweep.summary_table(rows)


def test_chart_plots_against_what_the_study_varies(tmp_path):
    by_size = [result_row(fake_metrics(a_cell(f"warehouse-{n}-seed0", robots=n))) for n in (2, 5)]
    by_fault = [result_row(fake_metrics(a_cell(faults=f))) for f in (FaultSet("none"), FaultSet("random:2", random=2))]
    assert (chart_axis(by_size), chart_axis(by_fault), chart_axis(by_size[:1])) == ("robots", "faults", "world")
    assert write_chart(tmp_path / "summary.png", by_size, title="t") == "robots"
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "summary.png")
    assert image.shape[0] > 300 and image.shape[1] > 800
    assert [p.name for p in tmp_path.iterdir()] == ["summary.png"]  # written whole: no temporary file left


def test_a_cell_is_complete_only_with_readable_metrics_of_the_same_parameters(tmp_path):
    cell = a_cell()
    assert complete_metrics(tmp_path, cell) is None
    write_metrics(tmp_path, cell, fake_metrics(cell))
    assert complete_metrics(tmp_path, cell)["cell"] == cell.parameters()
    assert complete_metrics(tmp_path, a_cell(sim=(("fps", 5),))) is None  # other sim overrides: run again
    (tmp_path / "cells" / cell.id / "metrics.json").write_text('{"world": ')  # a torn file (not by us)
    assert complete_metrics(tmp_path, cell) is None


def test_study_error_is_a_world_error_with_file_and_field():
    with pytest.raises(StudyError) as info:
        study_from_dict({"worlds": ["x.json"], "seeds": [1.5]}, source="s.yaml")
    assert (info.value.source, info.value.where) == ("s.yaml", "seeds[0]")


# ----------------------------------------------------------------------------------------------------------------
# Physics sweeps


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """The tiny study on the local backend, 2 jobs: (study file, output folder, outcome)."""
    folder = tmp_path_factory.mktemp("tiny")
    study = tiny_study(folder)
    out = folder / "out"
    outcome = sweep.run_sweep(load_study(study), out, jobs=2, progress=False)
    return study, out, outcome


@pytest.mark.slow
def test_tiny_study_gives_the_expected_rows_and_verdicts(tiny_sweep):
    _, out, outcome = tiny_sweep
    assert (outcome.ran, outcome.skipped, outcome.exit_code) == (8, 0, 0)
    rows = read_rows(out / "results.csv")
    assert [r["cell"] for r in rows] == TINY_IDS
    assert [(r["world"], r["algorithm"], r["seed"]) for r in rows] == [
        (w, a, s) for w in ("open", "tiny") for a in ("oca", "vg") for s in ("0", "1")]
    for r in rows:
        assert (r["verdict"], r["robots"], r["reached"], r["execution"], r["faults"], r["error"]) == (
            "pass", "2", "2", "adg", "none", "")
        assert (r["robot_obstacle_contacts"], r["robot_robot_contacts"]) == ("0", "0")
        # the simulated makespan is the planned one within the arrival tolerance (1 s)
        assert abs(float(r["makespan_s"]) - float(r["planned_makespan_s"])) < 1.0
        assert float(r["length_ratio_max"]) == pytest.approx(1.0, abs=1e-6)  # both worlds: VG = the optimum
    assert {r["path_length_m"] for r in rows if r["world"] == "open"} == {"8.0"}  # two straight 4 m trips
    # the start noise is drawn from the seed: the runs differ (the makespans may not: the robots keep the schedule)
    seeds = {r["seed"]: (r["makespan_s"], r["min_clearance_m"], r["max_arrival_deviation_s"]) for r in rows
             if r["cell"].startswith("tiny__vg")}
    assert seeds["0"] != seeds["1"]
    for cell in TINY_IDS:
        assert [p.name for p in (out / "cells" / cell).iterdir()] == ["metrics.json"]
    assert (out / "summary.png").stat().st_size > 10_000


@pytest.mark.slow
def test_one_and_two_jobs_give_the_same_rows(tiny_sweep, tmp_path):
    study, out, _ = tiny_sweep
    one = sweep.run_sweep(load_study(study), tmp_path / "one", jobs=1, progress=False)
    assert one.ran == 8
    assert without_timing(read_rows(tmp_path / "one" / "results.csv")) == without_timing(read_rows(out / "results.csv"))


@pytest.mark.slow
def test_a_rerun_skips_every_complete_cell_and_redoes_a_missing_one(tiny_sweep, tmp_path, capsys):
    study, out, first = tiny_sweep
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    again = sweep.run_sweep(load_study(study), copy, jobs=2, progress=False)
    assert (again.ran, again.skipped) == (0, 8)
    assert (copy / "results.csv").read_text() == (out / "results.csv").read_text()  # rebuilt from metrics.json
    (copy / "cells" / TINY_IDS[3] / "metrics.json").unlink()  # as if interrupted before that cell finished
    assert sweep.main([str(study), "--out", str(copy), "--jobs", "2"]) == 0
    assert "8 cells: 1 run, 7 skipped (complete); 8 pass, 0 fail, 0 error" in capsys.readouterr().out
    assert without_timing(read_rows(copy / "results.csv")) == without_timing(read_rows(out / "results.csv"))


@pytest.mark.slow
def test_a_cell_that_raises_gives_an_error_row_and_the_rest_complete(tmp_path, capsys):
    for name, data in (("open.json", OPEN), ("cramped.json", CRAMPED), ("hurried.json", HURRIED)):
        write(tmp_path, name, data)
    study = write(tmp_path, "s.yaml", "name: mixed\nworlds: [open.json, cramped.json, hurried.json]\n")
    out = tmp_path / "out"
    assert sweep.main([str(study), "--out", str(out), "--jobs", "2"]) == 1
    rows = {r["world"]: r for r in read_rows(out / "results.csv")}
    assert [r["cell"] for r in read_rows(out / "results.csv")] == [
        "cramped__oca__adg__none__seed0", "hurried__oca__adg__none__seed0", "open__oca__adg__none__seed0"]
    verdicts = (rows["open"]["verdict"], rows["hurried"]["verdict"], rows["cramped"]["verdict"])
    assert verdicts == ("pass", "fail", "error")
    assert rows["cramped"]["error"].startswith("UnresolvableConflictError: robots 'r1' and 'r2' cannot be separated: "
                                               "they start 0.650 m apart")
    assert rows["cramped"]["makespan_s"] == "" and rows["hurried"]["makespan_s"] == ""
    assert "did not reach its goal within 2.0 s" in rows["hurried"]["failures"]
    assert not (out / "cells" / "cramped__oca__adg__none__seed0").exists()  # nothing recorded: a rerun retries it
    text = capsys.readouterr().out
    assert "ERROR cramped__oca__adg__none__seed0: UnresolvableConflictError" in text
    again = sweep.run_sweep(load_study(study), out, jobs=2, progress=False, force=True)
    assert (again.ran, again.skipped, again.exit_code) == (3, 0, 1)


@pytest.mark.slow
def test_video_first_renders_one_video_per_world_and_algorithm(tmp_path):
    write(tmp_path, "open.json", OPEN)
    study = write(tmp_path, "s.yaml", "worlds: [open.json]\nseeds: [0, 1]\nvideo: first\n"
                                      "sim: {fps: 5, width: 128, height: 96}\n")
    outcome = sweep.run_sweep(load_study(study), tmp_path / "out", jobs=1, progress=False)
    assert outcome.exit_code == 0
    cells = tmp_path / "out" / "cells"
    assert sorted(p.name for p in (cells / "open__oca__adg__none__seed0").iterdir()) == ["metrics.json", "open.mp4"]
    assert [p.name for p in (cells / "open__oca__adg__none__seed1").iterdir()] == ["metrics.json"]


@pytest.mark.slow
def test_executions_and_faults_run_as_cells(tmp_path):
    write(tmp_path, "open.json", OPEN)
    study = write(tmp_path, "s.yaml", "worlds: [open.json]\nexecutions: [adg, open]\n"
                                      "faults: [none, 'random:1', 'r1:stall:1:2']\n")
    outcome = sweep.run_sweep(load_study(study), tmp_path / "out", jobs=2, progress=False)
    assert [r["error"] for r in outcome.rows] == [None] * 6
    metrics = {r["cell"]: json.loads((tmp_path / "out" / "cells" / r["cell"] / "metrics.json").read_text())
               for r in outcome.rows}
    assert metrics["open__oca__adg__faults-b781cefe__seed0"]["injected_faults"] == ["r1:stall:1:2"]
    (drawn,) = metrics["open__oca__open__random1__seed0"]["injected_faults"]
    assert drawn.split(":")[1] == "stall"
    stalled = [r for r in outcome.rows if r["faults"] == "r1:stall:1:2"]
    assert len(stalled) == 2 and all(r["makespan_s"] > r["planned_makespan_s"] + 1.0 for r in stalled)  # 2 s held


@pytest.mark.slow
def test_ray_backend_on_a_local_instance_gives_the_same_rows(tiny_sweep, tmp_path):
    pytest.importorskip("ray")
    study, out, _ = tiny_sweep
    outcome = sweep.run_sweep(load_study(study), tmp_path / "ray", backend="ray", jobs=2, progress=False)
    assert (outcome.ran, outcome.exit_code) == (8, 0)
    assert without_timing(read_rows(tmp_path / "ray" / "results.csv")) == without_timing(read_rows(out / "results.csv"))
