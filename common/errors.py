"""The project's exception hierarchy; commands turn these into one line and an exit code."""

from __future__ import annotations


class GridnavError(Exception):
    """Base of every error this project raises on purpose."""

    exit_code = 1


class ConfigError(GridnavError):
    """A map file, robot config or command-line flag is wrong (exit code 2)."""

    exit_code = 2


class FileFieldError(ConfigError):
    """A config file is wrong; the message names the file, the field and the problem."""

    def __init__(self, path: str, field: str | None, problem: str) -> None:
        self.path = path
        self.field = field
        self.problem = problem
        where = f"{path}: {field}: " if field else f"{path}: "
        super().__init__(where + problem)


class MapError(FileFieldError):
    """A map file is wrong."""


class RobotConfigError(FileFieldError):
    """A robot config file is wrong."""


class BusError(GridnavError):
    """The Zenoh session could not be opened or was lost."""


class MessageError(GridnavError):
    """Bytes on the wire that are not a valid message of the expected schema."""

