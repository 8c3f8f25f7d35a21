"""The two kinds of bad input a user can give the simulation, both ``ValueError``s whose
message names the file, key or field and says what is allowed."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene file (or scene data) that does not validate: one ``file:key.path: problem`` line
    per problem (``problem_line``)."""


def problem_line(source: str, key: str, problem: str) -> str:
    """``file:key: problem`` (``file: problem`` without a key), as compilers print them."""
    return f"{source}:{key}: {problem}" if key else f"{source}: {problem}"


class InputError(ValueError):
    """A bad command to a session (a pose, a parameter, a toggle): ``field: problem``."""
