"""Reading and checking config files (maps, robot configs): one clear line per mistake.

YAML is read safely: no tags that build objects, duplicate keys refused,
aliases refused before anything is built (an alias bomb costs nothing), and
libyaml's parser when PyYAML has it.
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Callable

import yaml

from common.errors import FileFieldError

MAX_FILE_BYTES = 4 << 20  # a config file larger than this is refused [bytes]

_SafeBase = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SafeBase):  # type: ignore[misc, valid-type]
    """A safe loader that refuses duplicate keys instead of keeping the last one."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if isinstance(key, (list, dict)):
            raise yaml.constructor.ConstructorError(None, None, "a key must be a plain value",
                                                    key_node.start_mark)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}",
                                                    key_node.start_mark)
        seen.add(key)
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

def _check_no_aliases(text: str, path: str, error: type[FileFieldError], what: str) -> None:
    """Refuse YAML aliases before anything is built: an alias bomb is never expanded."""
    try:
        for event in yaml.parse(text, Loader=_SafeBase):
            if isinstance(event, yaml.AliasEvent):
                line = event.start_mark.line + 1 if event.start_mark else "?"
                raise error(path, None, f"line {line}: YAML aliases (*name) are not allowed "
                                        f"in {what}")
    except yaml.YAMLError as exc:
        raise error(path, None, "not valid YAML: " + _yaml_problem(exc)) from None


def _yaml_problem(exc: yaml.YAMLError) -> str:
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    mark = getattr(exc, "problem_mark", None)
    if mark is not None:
        return f"{problem} (line {mark.line + 1}, column {mark.column + 1})"
    return problem




def read_file(path: str | Path, error: type[FileFieldError]) -> bytes:
    """A config file's bytes; ``error`` with one line if it cannot be read."""
    name = str(path)
    p = Path(path)
    if not p.exists():
        raise error(name, None, "no such file")
    if not p.is_file():
        raise error(name, None, "not a regular file")
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise error(name, None, f"file is {size} bytes; config files are at most {MAX_FILE_BYTES}")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise error(name, None, f"cannot read: {exc.strerror}") from None


def load_yaml_mapping(raw: bytes | str, path: str, error: type[FileFieldError], what: str,
                      preprocess: Callable[[str], str] | None = None) -> dict:
    """Text to a YAML mapping, safely; ``error`` with one line on any problem."""
    if isinstance(raw, bytes):
        if b"\x00" in raw:
            raise error(path, None, "not a text file (it contains NUL bytes)")
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise error(path, None, f"not UTF-8 text (bad byte at offset {exc.start})") from None
    else:
        text = raw
    if not text.strip():
        raise error(path, None, "file is empty")
    if preprocess is not None:
        text = preprocess(text)
    _check_no_aliases(text, path, error, what)
    try:
        doc = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a safe loader subclass
    except yaml.YAMLError as exc:
        raise error(path, None, "not valid YAML: " + _yaml_problem(exc)) from None
    if doc is None:
        raise error(path, None, "file is empty")
    if not isinstance(doc, dict):
        raise error(path, None, f"the top level must be a mapping of keys, got {kind(doc)}")
    return doc


def kind(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "nothing"
    return repr(value)



class FieldValidator:
    """Checks for the values of a parsed file, each failing with one clear line."""

    error: type[FileFieldError] = FileFieldError

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, field_name: str | None, problem: str) -> FileFieldError:
        return self.error(self.path, field_name, problem)

    def check_keys(self, where: str | None, doc: dict, allowed: tuple[str, ...],
                   required: tuple[str, ...]) -> None:
        for key in doc:
            if not isinstance(key, str) or key not in allowed:
                hint = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
                tip = f" (did you mean '{hint[0]}'?)" if hint else f" (expected one of: {', '.join(allowed)})"
                name = f"{where}.{key}" if where else str(key)
                raise self.fail(name, "unknown key" + tip)
        for key in required:
            if key not in doc:
                raise self.fail(where, f"missing key '{key}'") if where else \
                    self.fail(key, "missing key")

    def integer(self, name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(name, f"must be an integer, got {kind(value)}")
        return value

    def number(self, name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(name, f"must be a number, got {kind(value)}")
        return float(value)

    def flag(self, name: str, value: Any) -> bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise self.fail(name, f"must be 0 or 1, got {kind(value)}")

    def mapping(self, name: str, value: Any) -> dict:
        if not isinstance(value, dict):
            raise self.fail(name, f"must be a mapping, got {kind(value)}")
        return value

