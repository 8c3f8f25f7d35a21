"""The two kinds of bad input a user can give the simulation, both ``ValueError``s whose
message names the file, key or field and says what is allowed."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene file (or scene data) that does not validate: ``file: key.path: problem``."""


class InputError(ValueError):
    """A bad command to a session (a pose, a parameter, a toggle): ``field: problem``."""
