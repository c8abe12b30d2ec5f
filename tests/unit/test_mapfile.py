"""Map files: the seed's format read exactly, the English schema, and every user mistake."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.errors import MapError
from common.mapfile import MAX_SIDE, MapEvent, load_map, parse_map
from services.cli import main

REPO = Path(__file__).resolve().parents[2]
SEED_CONES = [(0, 0), (2, 1), (3, 1), (3, 2), (3, 3), (2, 3), (1, 3), (5, 0), (6, 0), (5, 3),
              (5, 4), (8, 1), (7, 2), (7, 3), (8, 3)]

GOOD_IT = """%YAML:1.0
Dimensione:
   altezza: 5
   lunghezza: 10
Inizio:
   x: 5
   y: 2
Arrivo:
   x: 8
   y: 2
Ostacoli:
   numero_ostacoli: 2
   x: [0, 2]
   y: [0, 1]
DrawMap: 1
TerzoPunto: 0
"""


def test_shipped_seed_map() -> None:
    spec = load_map(REPO / "config" / "mappa.yaml")
    assert (spec.rows, spec.cols) == (5, 10)
    assert spec.start == (5, 2) and spec.goal == (8, 2)
    assert list(spec.obstacles) == SEED_CONES
    assert spec.draw_map and spec.unknown_map
    mask = spec.blocked_mask()
    assert mask.shape == (5, 10) and mask[3, 5] and not mask[2, 5]  # indexed [y, x]


def test_seed_report_text_as_printed() -> None:
    # The report prints its file unindented and with `key:value`: read it as is.
    text = """%YAML:1.0
Dimensione:
altezza: 5
lunghezza: 10
Inizio:
x: 5
y: 2
Arrivo:
x: 8
y: 2
Ostacoli:
numero_ostacoli:0 #15
x:[] # [0, 2, 3, 3, 3, 2, 1, 5, 6, 5, 5, 8, 7, 7, 8]
y:[] # [0, 1, 1, 2, 3, 3, 3, 0, 0, 3, 4, 1, 2, 3, 3]
DrawMap: 1
TerzoPunto: 1
"""
    spec = parse_map(text, "report.yaml")
    assert (spec.rows, spec.cols, spec.start, spec.goal) == (5, 10, (5, 2), (8, 2))
    assert spec.obstacles == () and spec.draw_map and spec.unknown_map


def test_directive_variants_and_flow_style() -> None:
    for head in ("%YAML:1.0\n---\n", "%YAML 1.1\n---\n", ""):
        text = head + "Dimensione: {altezza: 2, lunghezza: 3}\nInizio: {x: 0, y: 0}\n" \
                      "Arrivo: {x: 2, y: 1}\n"
        spec = parse_map(text)
        assert (spec.rows, spec.cols, spec.goal) == (2, 3, (2, 1))
        assert not spec.unknown_map and spec.obstacles == ()


def test_english_schema_with_events() -> None:
    spec = load_map(REPO / "config" / "maps" / "moving.yaml")
    assert spec.unknown_map and spec.forget_after_moves == 6
    assert spec.events == (MapEvent(120.0, (3, 1), False), MapEvent(200.0, (6, 3), True))
    english = load_map(REPO / "config" / "maps" / "unknown.yaml")
    assert sorted(english.obstacles) == sorted(SEED_CONES)


def test_english_grid_picture() -> None:
    text = ("size: {rows: 3, cols: 4}\nstart: [0, 0]\ngoal: [3, 2]\nobstacles: [[3, 0]]\n"
            "grid: |\n  ..#.\n  .@..\n  ....\n")
    spec = parse_map(text)
    mask = spec.blocked_mask()
    assert mask[2, 2] and mask[1, 1] and mask[0, 3]  # first line is the north row (y = 2)
    assert mask.sum() == 3 and spec.cone_count() == 3
    assert spec.cones() == [(3, 0), (1, 1), (2, 2)]


@pytest.mark.parametrize("name", ["free", "known", "unknown", "moving", "unreachable"])
def test_scenario_files_load(name: str) -> None:
    load_map(REPO / "config" / "maps" / f"{name}.yaml")


def _with(old: str, new: str) -> str:
    assert old in GOOD_IT, old
    return GOOD_IT.replace(old, new)


BAD = {
    "missing key": (GOOD_IT.replace("Arrivo:\n   x: 8\n   y: 2\n", ""), "Arrivo: missing key"),
    "missing sub-key": (_with("   y: 2\nOstacoli", "Ostacoli"), "Arrivo: missing key 'y'"),
    "unknown key": (_with("Arrivo:", "Arivo:"), "Arivo: unknown key (did you mean 'Arrivo'?)"),
    "unknown sub-key": (_with("altezza", "altezz"),
                        "Dimensione.altezz: unknown key (did you mean 'altezza'?)"),
    "non-integer": (_with("altezza: 5", "altezza: cinque"),
                    "Dimensione.altezza: must be an integer, got 'cinque'"),
    "float": (_with("   x: 5\n", "   x: 5.5\n"), "Inizio.x: must be an integer, got 5.5"),
    "boolean as integer": (_with("lunghezza: 10", "lunghezza: true"),
                           "Dimensione.lunghezza: must be an integer, got a boolean"),
    "negative size": (_with("altezza: 5", "altezza: -5"),
                      "Dimensione.altezza: must be at least 1, got -5"),
    "zero size": (_with("lunghezza: 10", "lunghezza: 0"),
                  "Dimensione.lunghezza: must be at least 1, got 0"),
    "oversized": (_with("lunghezza: 10", "lunghezza: 100000"),
                  f"Dimensione.lunghezza: 100000 is over the cap of {MAX_SIDE} cells"),
    "start out of bounds": (_with("   x: 5\n", "   x: 10\n"),
                            "Inizio: (10, 2) is outside the map (x 0..9, y 0..4)"),
    "goal out of bounds": (_with("   y: 2\nOstacoli", "   y: -1\nOstacoli"),
                           "Arrivo: (8, -1) is outside the map"),
    "start on a cone": (_with("x: [0, 2]", "x: [5, 2]").replace("y: [0, 1]", "y: [2, 1]"),
                        "Inizio: start (5, 2) is on a cone listed in Ostacoli"),
    "goal on a cone": (_with("x: [0, 2]", "x: [8, 2]").replace("y: [0, 1]", "y: [2, 1]"),
                       "Arrivo: goal (8, 2) is on a cone listed in Ostacoli"),
    "count mismatch": (_with("numero_ostacoli: 2", "numero_ostacoli: 3"),
                       "Ostacoli.numero_ostacoli: says 3 but x and y list 2 cones"),
    "x y lengths": (_with("y: [0, 1]", "y: [0]"), "Ostacoli: x has 2 values but y has 1"),
    "cone out of bounds": (_with("x: [0, 2]", "x: [0, 20]"), "Ostacoli[1]: (20, 1) is outside"),
    "flag not 0/1": (_with("DrawMap: 1", "DrawMap: 2"), "DrawMap: must be 0 or 1, got 2"),
    "negative event time": (GOOD_IT + "events:\n  - {t: -1, add: [1, 1]}\n",
                            "events[0].t: must not be negative, got -1.0"),
    "event out of bounds": (GOOD_IT + "events:\n  - {t: 3, remove: [1, 9]}\n",
                            "events[0].remove: (1, 9) is outside the map"),
    "event without action": (GOOD_IT + "events:\n  - {t: 3}\n",
                             "events[0]: needs exactly one of 'add' or 'remove'"),
    "empty file": ("", "file is empty"),
    "only comments": ("# nothing\n\n", "file is empty"),
    "not YAML": ("Dimensione: [1, 2\nInizio: {", "not valid YAML"),
    "not a mapping": ("- 1\n- 2\n", "the top level must be a mapping of keys, got a list"),
    "scalar document": ("hello\n", "the top level must be a mapping of keys, got 'hello'"),
    "duplicate key": (GOOD_IT + "DrawMap: 0\n", "duplicate key 'DrawMap'"),
    "mixed schemas": (GOOD_IT + "size: {rows: 2, cols: 2}\n", "mixes the seed's keys"),
    "english unknown key": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\nobstacle: []\n",
                            "obstacle: unknown key (did you mean 'obstacles'?)"),
    "english bad obstacle": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\n"
                             "obstacles: [[0, 1, 2]]\n", "obstacles[0]: must be {x, y} or [x, y]"),
    "grid rows": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\ngrid: |\n  ..\n",
                  "grid: has 1 rows but size.rows is 2"),
    "grid width": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\ngrid: |\n  ..\n  ...\n",
                   "grid: row 2 from the top has 3 cells but size.cols is 2"),
    "grid char": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\ngrid: |\n  .x\n  ..\n",
                  "grid: row 1 from the top, column 1: 'x' is not '.'"),
    "grid on start": ("size: {rows: 2, cols: 2}\nstart: [0, 0]\ngoal: [1, 1]\ngrid: |\n  ..\n  #.\n",
                      "start: start (0, 0) is on a cone drawn in grid"),
    "python tag": ("!!python/object/apply:os.system ['true']\n", "not valid YAML"),
}

FLEET = "size: {rows: 5, cols: 10}\nobstacles: [[0, 0], [2, 1]]\nrobots:\n"


def _robots(*lines: str) -> str:
    return FLEET + "".join(f"  - {line}\n" for line in lines)


ADA = "{name: ada, start: [0, 1], goal: [9, 4]}"
BAD.update({
    "fleet with a top-level start": ("start: [1, 1]\n" + _robots(ADA),
                                     "robots: a fleet's starts and goals are its robots'"),
    "fleet of none": (FLEET.replace("robots:\n", "robots: []\n"), "robots: lists no robot"),
    "fleet not a list": (FLEET.replace("robots:\n", "robots: ada\n"),
                         "robots: must be a list of {name, start, goal}, got 'ada'"),
    "fleet bad name": (_robots("{name: Ada, start: [0, 1], goal: [9, 4]}"),
                       "robots[0].name: 'Ada' is not a name of the form [a-z][a-z0-9_-]*"),
    "fleet name with a slash": (_robots("{name: a/b, start: [0, 1], goal: [9, 4]}"),
                                "robots[0].name: 'a/b' is not a name"),
    "fleet duplicate name": (_robots(ADA, "{name: ada, start: [1, 1], goal: [8, 4]}"),
                             "robots[1].name: 'ada' is already the name of robots[0] (ada)"),
    "fleet shared start": (_robots(ADA, "{name: bob, start: [0, 1], goal: [8, 4]}"),
                           "robots[1].start: (0, 1) is already the start of robots[0] (ada)"),
    "fleet shared goal": (_robots(ADA, "{name: bob, start: [1, 1], goal: [9, 4]}"),
                          "robots[1].goal: (9, 4) is already the goal of robots[0] (ada)"),
    "fleet start on a cone": (_robots(ADA, "{name: bob, start: [2, 1], goal: [8, 4]}"),
                              "robots[1].start: start (2, 1) is on a cone listed in obstacles"),
    "fleet goal on a cone": (_robots("{name: ada, start: [0, 1], goal: [0, 0]}"),
                             "robots[0].goal: goal (0, 0) is on a cone listed in obstacles"),
    "fleet goal outside": (_robots("{name: ada, start: [0, 1], goal: [10, 4]}"),
                           "robots[0].goal: (10, 4) is outside the map"),
    "fleet bad heading": (_robots("{name: ada, start: [0, 1], goal: [9, 4], heading: up}"),
                          "robots[0].heading: must be N, E, S or W, got 'up'"),
    "fleet unknown robot key": (_robots("{name: ada, start: [0, 1], goal: [9, 4], goals: []}"),
                                "robots[0].goals: unknown key (did you mean 'goal'?)"),
    "fleet too large": (_robots(*(f"{{name: r{i}, start: [{i % 10}, {i // 10 + 1}], "
                                  f"goal: [{i % 10}, {i // 10 + 1}]}}" for i in range(65))),
                        "robots: lists 65 robots; at most 64"),
    "fleet in the seed's schema": (GOOD_IT + "robots: []\n", "mixes the seed's keys"),
})


def test_fleet_file() -> None:
    spec = parse_map(_robots(ADA, "{name: bob-2, start: [9, 4], goal: [0, 1], heading: w}"))
    assert [(r.name, r.start, r.goal, r.heading.value) for r in spec.robots] == \
        [("ada", (0, 1), (9, 4), "N"), ("bob-2", (9, 4), (0, 1), "W")]
    assert (spec.start, spec.goal) == ((0, 1), (9, 4))  # the first robot's
    assert spec.fleet == spec.robots


def test_a_fleet_of_one_is_the_single_robot_mission() -> None:
    one = parse_map(_robots(ADA))
    single = parse_map("size: {rows: 5, cols: 10}\nobstacles: [[0, 0], [2, 1]]\n"
                       "start: [0, 1]\ngoal: [9, 4]\n")
    assert (one.start, one.goal, one.obstacles) == (single.start, single.goal, single.obstacles)
    assert [(r.start, r.goal) for r in one.fleet] == [(r.start, r.goal) for r in single.fleet]
    assert single.robots == () and single.fleet[0].name == "robot"


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_give_one_line_and_exit_2(case: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    text, expected = BAD[case]
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MapError) as err:
        load_map(path)
    assert str(err.value).startswith(f"{path}: ")
    assert expected in str(err.value), str(err.value)
    assert main(["check", str(path)]) == 2
    out = capsys.readouterr()
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0]
    assert out.out == ""


def test_binary_and_missing_files(tmp_path: Path) -> None:
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(MapError, match="not a text file"):
        load_map(junk)
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"Dimensione: \xe8\n")
    with pytest.raises(MapError, match="not UTF-8 text"):
        load_map(latin)
    with pytest.raises(MapError, match="no such file"):
        load_map(tmp_path / "nope.yaml")
    with pytest.raises(MapError, match="not a regular file"):
        load_map(tmp_path)


def test_alias_bomb_is_refused_fast(tmp_path: Path) -> None:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 12):
        prev = f"*a{i - 1}"
        lines.append(f"a{i}: &a{i} [{', '.join([prev] * 9)}]")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\n")
    t0 = time.monotonic()
    with pytest.raises(MapError, match="aliases"):
        load_map(bomb)
    assert time.monotonic() - t0 < 1.0


def test_check_command_as_a_process(tmp_path: Path) -> None:
    ok = subprocess.run([sys.executable, "-m", "services.cli", "check", "config/mappa.yaml"],
                        cwd=REPO, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith("config/mappa.yaml: ok: 5 rows x 10 cols")
    bad = tmp_path / "bad.yaml"
    bad.write_text(BAD["unknown key"][0])
    res = subprocess.run([sys.executable, "-m", "services.cli", "check", str(bad)],
                         cwd=REPO, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "Traceback" not in res.stderr
    assert "did you mean 'Arrivo'?" in res.stderr


def test_a_fleet_checked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "fleet.yaml"
    path.write_text(_robots(ADA, "{name: bob, start: [9, 4], goal: [0, 1], heading: W}"))
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 robots (ada (0, 1) to (9, 4), bob (9, 4) to (0, 1))" in out
    assert "shortest paths: ada 12 moves, bob 12 moves" in out


def test_a_lone_robot_s_heading_is_the_start_heading() -> None:
    assert parse_map(_robots("{name: ada, start: [0, 1], goal: [9, 4], heading: E}")) \
        .start_heading.value == "E"
    assert parse_map(GOOD_IT).start_heading.value == "N"
