"""Map files: the seed's OpenCV FileStorage YAML, and an English schema.

The seed's format (its ``mappa.yaml``)::

    %YAML:1.0
    Dimensione:
       altezza: 5          # rows
       lunghezza: 10       # columns
    Inizio:   {x: 5, y: 2}
    Arrivo:   {x: 8, y: 2}
    Ostacoli:
       numero_ostacoli: 2
       x: [0, 2]
       y: [0, 1]
    DrawMap: 1             # draw the map
    TerzoPunto: 1          # obstacles unknown: scan with the sonar

The English schema has ``size`` {rows, cols}, ``start`` / ``goal`` {x, y},
``obstacles`` [[x, y], ...], ``draw_map``, ``unknown_map``, and ``grid``: the
arena drawn as a block string, north row first, ``.`` free and ``#`` (or
``@``, ``T``) a cone; it suits large occupancy grids, where a list of
coordinate pairs is slow to parse. Both schemas accept the optional
``events``, ``cell_size_m``, ``forget_after_moves`` and ``seed``.
x = column (east), y = row (north), (0, 0) is the south-west cell.

A fleet (English schema only) lists ``robots`` instead of ``start`` and
``goal``: up to 64 of ``{name, start: [x, y], goal: [x, y]}``, each with an
optional ``heading`` (N, E, S or W; default N). Names are
``[a-z][a-z0-9_-]*`` and distinct; no two robots share a start or a goal.
A file with one robot is the same mission as a single-robot file.

The seed's report prints its file without indentation and with ``key:value``
for some keys; that layout is read too. Every mistake raises one
:class:`MapError` naming the file, the field and the problem.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import MapError
from common.cells import Cell, Heading
from common.validate import FieldValidator, kind as _kind, load_yaml_mapping, read_file

MAX_SIDE = 4096          # cap on rows and on columns [cells]
DEFAULT_CELL_SIZE_M = 0.30
DEFAULT_FORGET_AFTER_MOVES = 20
MAX_ROBOTS = 64
ROBOT_NAME = re.compile(r"[a-z][a-z0-9_-]*")

_IT_SECTIONS = {
    "Dimensione": ("altezza", "lunghezza"),
    "Inizio": ("x", "y"),
    "Arrivo": ("x", "y"),
    "Ostacoli": ("numero_ostacoli", "x", "y"),
}
_IT_FLAGS = ("DrawMap", "TerzoPunto")
_EN_KEYS = ("size", "start", "goal", "robots", "obstacles", "grid", "draw_map", "unknown_map")
_GRID_FREE = "."
_GRID_CONE = "#@T"
_COMMON_OPTIONAL = ("events", "cell_size_m", "forget_after_moves", "seed")
_IT_KEYS = tuple(_IT_SECTIONS) + _IT_FLAGS + _COMMON_OPTIONAL
_EN_ALL = _EN_KEYS + _COMMON_OPTIONAL
_ALL_KEY_NAMES = sorted(set(_IT_KEYS) | set(_EN_ALL) | {k for v in _IT_SECTIONS.values() for k in v}
                        | {"rows", "cols", "t", "add", "remove", "name", "heading"})


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the arena: its name (its keys' prefix in a fleet), start, goal, heading."""

    name: str
    start: Cell
    goal: Cell
    heading: Heading = Heading.N


@dataclass(frozen=True)
class MapEvent:
    """A cone the simulator adds (``add``) or removes at simulated time ``t_s``."""

    t_s: float
    cell: Cell
    add: bool


@dataclass(frozen=True)
class MapSpec:
    """A validated map file."""

    rows: int
    cols: int
    start: Cell
    goal: Cell
    obstacles: tuple[Cell, ...] = ()
    draw_map: bool = False
    unknown_map: bool = False
    events: tuple[MapEvent, ...] = ()
    cell_size_m: float = DEFAULT_CELL_SIZE_M
    forget_after_moves: int = DEFAULT_FORGET_AFTER_MOVES
    seed: int = 0
    path: str = field(default="<map>", compare=False)
    # Cones drawn in the English schema's ``grid``, bool [y, x]; None if none.
    grid_mask: np.ndarray | None = field(default=None, compare=False, repr=False)
    # The robots a ``robots`` list names, in its order (``start`` and ``goal`` are the
    # first's); empty for a file with a top-level start and goal.
    robots: tuple[RobotSpec, ...] = ()

    @property
    def fleet(self) -> tuple[RobotSpec, ...]:
        """Every robot of the arena: the listed ones, or the single robot (named ``robot``)."""
        return self.robots or (RobotSpec("robot", self.start, self.goal),)

    def for_robot(self, name: str) -> "MapSpec":
        """The mission of the robot ``name`` of this arena: its start, goal and heading."""
        for robot in self.fleet:
            if robot.name == name:
                return replace(self, start=robot.start, goal=robot.goal, robots=(robot,))
        raise MapError(f"{self.path}: robots: no robot named {name!r} (the file has "
                       f"{', '.join(r.name for r in self.fleet)})")

    @property
    def start_heading(self) -> Heading:
        """Where the (first) robot faces at its start: its ``heading``, else N (the seed's)."""
        return self.fleet[0].heading

    def blocked_mask(self) -> np.ndarray:
        """Every cone of the map as a bool array of shape (rows, cols), indexed [y, x]."""
        mask = np.zeros((self.rows, self.cols), dtype=bool) if self.grid_mask is None \
            else self.grid_mask.copy()
        for x, y in self.obstacles:
            mask[y, x] = True
        return mask

    def cones(self) -> list[Cell]:
        """Every cone (listed and drawn), listed ones first."""
        if self.grid_mask is None:
            return list(self.obstacles)
        listed = set(self.obstacles)
        ys, xs = np.nonzero(self.grid_mask)
        return list(self.obstacles) + [(int(x), int(y)) for y, x in zip(ys, xs)
                                       if (int(x), int(y)) not in listed]

    def cone_count(self) -> int:
        return int(self.blocked_mask().sum())

    def summary(self) -> str:
        mode = "unknown obstacles (sonar scan)" if self.unknown_map else "known obstacles"
        ends = [f"start {self.start}", f"goal {self.goal}"] if len(self.fleet) == 1 else \
            [f"{len(self.robots)} robots (" + ", ".join(f"{r.name} {r.start} to {r.goal}"
                                                       for r in self.robots) + ")"]
        parts = [f"{self.rows} rows x {self.cols} cols", *ends, f"{self.cone_count()} cones", mode]
        if self.events:
            parts.append(f"{len(self.events)} events")
        if self.draw_map:
            parts.append("draw map")
        return ", ".join(parts)


_DIRECTIVE = re.compile(r"^\s*%YAML[:\s]\s*\d+(\.\d+)?\s*$")
_KEY_NO_SPACE = re.compile(r"^(\s*)(" + "|".join(map(re.escape, _ALL_KEY_NAMES)) + r"):(?=[^\s])")
_SECTION_HEADER = re.compile(r"^(" + "|".join(_IT_SECTIONS) + r")\s*:\s*(#.*)?$")


def _normalise_seed_text(text: str) -> str:
    """Turn the seed's OpenCV-style text into YAML that PyYAML reads.

    Drops the ``%YAML:1.0`` directive (PyYAML wants ``%YAML 1.1``), writes
    ``key: value`` for ``key:value``, and indents unindented sub-keys under
    their section (``Dimensione:`` then ``altezza: 5`` on the next line).
    Line numbers are kept, so YAML errors still point at the right line.
    """
    lines = text.splitlines()
    out: list[str] = []
    section: str | None = None
    seen_content = False
    for line in lines:
        if not seen_content and _DIRECTIVE.match(line):
            out.append("")
            continue
        if line.strip():
            seen_content = True
        line = _KEY_NO_SPACE.sub(r"\1\2: ", line)
        header = _SECTION_HEADER.match(line)
        if header:
            section = header.group(1)
        elif section and line[:1] not in (" ", "\t", "#", "") and \
                line.split(":", 1)[0].strip() in _IT_SECTIONS[section]:
            line = "    " + line
        elif line[:1] not in (" ", "\t", "#", ""):
            section = None
        out.append(line)
    return "\n".join(out) + "\n"


def load_map(path: str | Path) -> MapSpec:
    """Read and validate a map file; raise :class:`MapError` with one clear line."""
    return parse_map(read_file(path, MapError), str(path))


def parse_map(raw: bytes | str, path: str = "<map>") -> MapSpec:
    """Validate map-file content (bytes or text); ``path`` names it in errors."""
    doc = load_yaml_mapping(raw, path, MapError, "map files", _normalise_seed_text)
    return _MapValidator(path).map_spec(doc)


class _MapValidator(FieldValidator):
    error = MapError

    def side(self, name: str, value: Any) -> int:
        n = self.integer(name, value)
        if n <= 0:
            raise self.fail(name, f"must be at least 1, got {n}")
        if n > MAX_SIDE:
            raise self.fail(name, f"{n} is over the cap of {MAX_SIDE} cells")
        return n

    def cell(self, name: str, value: Any, rows: int, cols: int) -> Cell:
        if isinstance(value, dict):
            self.check_keys(name, value, ("x", "y"), ("x", "y"))
            x, y = value["x"], value["y"]
        elif isinstance(value, (list, tuple)) and len(value) == 2:
            x, y = value
        else:
            raise self.fail(name, f"must be {{x, y}} or [x, y], got {_kind(value)}")
        x = self.integer(f"{name}.x", x)
        y = self.integer(f"{name}.y", y)
        if not (0 <= x < cols and 0 <= y < rows):
            raise self.fail(name, f"({x}, {y}) is outside the map (x 0..{cols - 1}, y 0..{rows - 1})")
        return (x, y)

    def map_spec(self, doc: dict) -> MapSpec:
        italian = any(k in doc for k in _IT_SECTIONS) or any(k in doc for k in _IT_FLAGS)
        english = any(k in doc for k in _EN_KEYS)
        if italian and english:
            raise self.fail(None, "mixes the seed's keys (Dimensione, ...) with English keys "
                                  "(size, ...); use one schema")
        if italian or not english:
            return self.italian(doc)
        return self.english(doc)

    def italian(self, doc: dict) -> MapSpec:
        self.check_keys(None, doc, _IT_KEYS, ("Dimensione", "Inizio", "Arrivo"))
        dims = self.mapping("Dimensione", doc["Dimensione"])
        self.check_keys("Dimensione", dims, ("altezza", "lunghezza"), ("altezza", "lunghezza"))
        rows = self.side("Dimensione.altezza", dims["altezza"])
        cols = self.side("Dimensione.lunghezza", dims["lunghezza"])
        start = self.cell("Inizio", self.mapping("Inizio", doc["Inizio"]), rows, cols)
        goal = self.cell("Arrivo", self.mapping("Arrivo", doc["Arrivo"]), rows, cols)
        obstacles: list[Cell] = []
        if doc.get("Ostacoli") is not None:
            obs = self.mapping("Ostacoli", doc["Ostacoli"])
            self.check_keys("Ostacoli", obs, ("numero_ostacoli", "x", "y"), ("numero_ostacoli",))
            count = self.integer("Ostacoli.numero_ostacoli", obs["numero_ostacoli"])
            xs = obs.get("x", [])
            ys = obs.get("y", [])
            for key, values in (("x", xs), ("y", ys)):
                if not isinstance(values, list):
                    raise self.fail(f"Ostacoli.{key}", f"must be a list, got {_kind(values)}")
            if len(xs) != len(ys):
                raise self.fail("Ostacoli", f"x has {len(xs)} values but y has {len(ys)}")
            if count != len(xs):
                raise self.fail("Ostacoli.numero_ostacoli",
                                f"says {count} but x and y list {len(xs)} cones")
            for i, (x, y) in enumerate(zip(xs, ys)):
                xi = self.integer(f"Ostacoli.x[{i}]", x)
                yi = self.integer(f"Ostacoli.y[{i}]", y)
                obstacles.append(self.cell(f"Ostacoli[{i}]", [xi, yi], rows, cols))
        draw = self.flag("DrawMap", doc.get("DrawMap", 0))
        unknown = self.flag("TerzoPunto", doc.get("TerzoPunto", 0))
        return self.finish(doc, rows, cols, start, goal, obstacles, draw, unknown,
                           ("Inizio", "Arrivo", "Ostacoli"))

    def english(self, doc: dict) -> MapSpec:
        fleet = "robots" in doc
        if fleet and ("start" in doc or "goal" in doc):
            raise self.fail("robots", "a fleet's starts and goals are its robots': "
                                      "drop the top-level start and goal")
        self.check_keys(None, doc, _EN_ALL, ("size", "robots") if fleet else ("size", "start", "goal"))
        size = self.mapping("size", doc["size"])
        self.check_keys("size", size, ("rows", "cols"), ("rows", "cols"))
        rows = self.side("size.rows", size["rows"])
        cols = self.side("size.cols", size["cols"])
        robots = self.robots(doc["robots"], rows, cols) if fleet else ()
        start = robots[0].start if fleet else self.cell("start", doc["start"], rows, cols)
        goal = robots[0].goal if fleet else self.cell("goal", doc["goal"], rows, cols)
        obstacles: list[Cell] = []
        raw = doc.get("obstacles") or []
        if not isinstance(raw, list):
            raise self.fail("obstacles", f"must be a list of [x, y], got {_kind(raw)}")
        for i, item in enumerate(raw):
            obstacles.append(self.cell(f"obstacles[{i}]", item, rows, cols))
        grid = self.grid(doc.get("grid"), rows, cols)
        draw = self.flag("draw_map", doc.get("draw_map", False))
        unknown = self.flag("unknown_map", doc.get("unknown_map", False))
        return self.finish(doc, rows, cols, start, goal, obstacles, draw, unknown,
                           ("start", "goal", "obstacles"), grid, robots)

    def robots(self, raw: Any, rows: int, cols: int) -> tuple[RobotSpec, ...]:
        if not isinstance(raw, list):
            raise self.fail("robots", f"must be a list of {{name, start, goal}}, got {_kind(raw)}")
        if not raw:
            raise self.fail("robots", "lists no robot")
        if len(raw) > MAX_ROBOTS:
            raise self.fail("robots", f"lists {len(raw)} robots; at most {MAX_ROBOTS}")
        out: list[RobotSpec] = []
        for i, item in enumerate(raw):
            where = f"robots[{i}]"
            item = self.mapping(where, item)
            self.check_keys(where, item, ("name", "start", "goal", "heading"),
                            ("name", "start", "goal"))
            name = item["name"]
            if not isinstance(name, str) or not ROBOT_NAME.fullmatch(name):
                raise self.fail(f"{where}.name", f"{name!r} is not a name of the form "
                                                  "[a-z][a-z0-9_-]* (lower case, then digits, _ or -)")
            heading = item.get("heading", "N")
            try:
                heading = Heading(heading)
            except ValueError:
                raise self.fail(f"{where}.heading", f"must be N, E, S or W, got {heading!r}") from None
            robot = RobotSpec(name, self.cell(f"{where}.start", item["start"], rows, cols),
                              self.cell(f"{where}.goal", item["goal"], rows, cols), heading)
            for j, other in enumerate(out):
                for what, mine, theirs in (("name", robot.name, other.name),
                                           ("start", robot.start, other.start),
                                           ("goal", robot.goal, other.goal)):
                    if mine == theirs:
                        raise self.fail(f"{where}.{what}", f"{mine!r} is already the {what} "
                                                            f"of robots[{j}] ({other.name})")
            out.append(robot)
        return tuple(out)

    def grid(self, raw: Any, rows: int, cols: int) -> np.ndarray | None:
        """The ``grid`` picture as a cone mask [y, x] (its first line is the north row)."""
        if raw is None:
            return None
        if not isinstance(raw, str):
            raise self.fail("grid", f"must be a block string (grid: |), got {_kind(raw)}")
        lines = [line.rstrip() for line in raw.splitlines() if line.strip()]
        if len(lines) != rows:
            raise self.fail("grid", f"has {len(lines)} rows but size.rows is {rows}")
        for i, line in enumerate(lines):
            if len(line) != cols:
                raise self.fail("grid", f"row {i + 1} from the top has {len(line)} cells "
                                        f"but size.cols is {cols}")
        chars = np.frombuffer("".join(lines).encode("utf-8", "replace"), dtype=np.uint8)
        if chars.size != rows * cols:
            raise self.fail("grid", f"only {_GRID_FREE!r} and {', '.join(map(repr, _GRID_CONE))} "
                                    "are allowed")
        cone = np.isin(chars, np.frombuffer(_GRID_CONE.encode(), dtype=np.uint8))
        bad = ~cone & (chars != ord(_GRID_FREE))
        if bad.any():
            i = int(np.argmax(bad))
            raise self.fail("grid", f"row {i // cols + 1} from the top, column {i % cols}: "
                                    f"{chr(chars[i])!r} is not {_GRID_FREE!r} or one of "
                                    f"{', '.join(map(repr, _GRID_CONE))}")
        return cone.reshape(rows, cols)[::-1].copy()

    def finish(self, doc: dict, rows: int, cols: int, start: Cell, goal: Cell,
               obstacles: list[Cell], draw: bool, unknown: bool,
               names: tuple[str, str, str], grid: np.ndarray | None = None,
               robots: tuple[RobotSpec, ...] = ()) -> MapSpec:
        cones = set(obstacles)
        ends = [(what, name, cell) for what, name, cell in
                (("start", names[0], start), ("goal", names[1], goal))] if not robots else \
            [(what, f"robots[{i}].{what}", cell) for i, r in enumerate(robots)
             for what, cell in (("start", r.start), ("goal", r.goal))]
        for what, name, cell in ends:
            if cell in cones:
                raise self.fail(name, f"{what} {cell} is on a cone listed in {names[2]}")
            if grid is not None and grid[cell[1], cell[0]]:
                raise self.fail(name, f"{what} {cell} is on a cone drawn in grid")
        events = self.events(doc.get("events"), rows, cols)
        cell_size = self.number("cell_size_m", doc.get("cell_size_m", DEFAULT_CELL_SIZE_M))
        if not 0.05 <= cell_size <= 5.0:
            raise self.fail("cell_size_m", f"must be between 0.05 and 5 metres, got {cell_size}")
        forget = self.integer("forget_after_moves",
                              doc.get("forget_after_moves", DEFAULT_FORGET_AFTER_MOVES))
        if forget < 0:
            raise self.fail("forget_after_moves", f"must be 0 (never forget) or more, got {forget}")
        seed = self.integer("seed", doc.get("seed", 0))
        return MapSpec(rows=rows, cols=cols, start=start, goal=goal,
                       obstacles=tuple(dict.fromkeys(obstacles)), draw_map=draw,
                       unknown_map=unknown, events=events, cell_size_m=cell_size,
                       forget_after_moves=forget, seed=seed, path=self.path, grid_mask=grid,
                       robots=robots)

    def events(self, raw: Any, rows: int, cols: int) -> tuple[MapEvent, ...]:
        if raw is None:
            return ()
        if not isinstance(raw, list):
            raise self.fail("events", f"must be a list of {{t, add}} or {{t, remove}}, got {_kind(raw)}")
        out = []
        for i, item in enumerate(raw):
            name = f"events[{i}]"
            item = self.mapping(name, item)
            self.check_keys(name, item, ("t", "add", "remove"), ("t",))
            if ("add" in item) == ("remove" in item):
                raise self.fail(name, "needs exactly one of 'add' or 'remove'")
            t = self.number(f"{name}.t", item["t"])
            if t < 0:
                raise self.fail(f"{name}.t", f"must not be negative, got {t}")
            add = "add" in item
            cell = self.cell(f"{name}.{'add' if add else 'remove'}",
                             item["add" if add else "remove"], rows, cols)
            out.append(MapEvent(t_s=t, cell=cell, add=add))
        return tuple(sorted(out, key=lambda e: e.t_s))
