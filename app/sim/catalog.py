"""The scene catalog: scene ids -> scene files, from the built-in folder and the folders and
files the server was given. Every lookup of a scene by id goes through one catalog
(``scene.CATALOG``), so the API, the landing page, the console's scene menu and the command
line list the same scenes, and a client names a scene by id only: no path a client gives is
ever opened.

A scene's id is its file's ``id`` key (the file name without ``.toml`` when the file cannot be
read). A scene is available when its file validates and its robots and constraints build; an
unavailable one is listed with its problem and the scene's ``install`` hint (e.g. an optional
package to install), and loading it is a SceneError saying so. Entries are cached per file
and rebuilt when the file changes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import SceneError, problem_line
from .rig import Rig


@dataclass(frozen=True)
class SceneEntry:
    id: str
    path: Path
    title: str
    description: str
    install: str  # how to make an unavailable scene available ("" when the scene does not say)
    builtin: bool
    problem: str | None  # why the scene cannot be loaded; None when it can
    duplicate_of: Path | None = None  # an earlier file with the same id (this one is not used)

    @property
    def available(self) -> bool:
        return self.problem is None


class SceneCatalog:
    """Scene files by id; ``load_file(path) -> Scene`` and ``read(path) -> dict`` read them."""

    def __init__(self, load_file: Callable[[Path], Any], read: Callable[[Path], dict], builtin: Sequence[Path]):
        self._load, self._read = load_file, read
        self._builtin = [Path(d) for d in builtin]
        self._dirs: list[Path] = []
        self._files: list[Path] = []
        self._cache: dict[Path, tuple[tuple[int, int], SceneEntry]] = {}
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ configuration
    def add_dir(self, folder: str | Path) -> list[str]:
        """Add every ``*.toml`` of ``folder`` (SceneError if it is no folder or an id repeats);
        returns the ids it adds."""
        folder = Path(folder).resolve()
        if not folder.is_dir():
            raise SceneError(f"{folder}: no such folder of scenes")
        return self.use([*self._dirs, folder], self._files)

    def add_file(self, path: str | Path) -> str:
        """Add one scene file; returns its id (SceneError if it is missing or its id is taken)."""
        path = Path(path).resolve()
        if not path.is_file():
            raise SceneError(f"{path}: no such scene file")
        self.use(self._dirs, [*self._files, path])
        return self._entry(path, False).id

    @property
    def added(self) -> tuple[list[Path], list[Path]]:
        """The folders and files added to the built-in scenes."""
        return list(self._dirs), list(self._files)

    def use(self, dirs: list[Path], files: list[Path]) -> list[str]:
        """Use these folders and files besides the built-in ones, unless an id would repeat
        (SceneError; nothing changes); returns the ids that are new."""
        dirs, files = [Path(d).resolve() for d in dirs], [Path(f).resolve() for f in files]
        before, old = {e.id for e in self.entries()}, (self._dirs, self._files)
        self._dirs, self._files = dirs, files
        entries = self.entries()
        dup = [e for e in entries if e.duplicate_of is not None]
        if dup:
            self._dirs, self._files = old
            raise SceneError("\n".join(problem_line(str(e.path), "id", e.problem) for e in dup))
        return sorted({e.id for e in entries} - before)

    # ------------------------------------------------------------------ lookups
    def _paths(self) -> list[tuple[Path, bool]]:
        out = [(p, True) for d in self._builtin for p in sorted(d.glob("*.toml"))]
        out += [(p, False) for d in self._dirs for p in sorted(d.glob("*.toml"))]
        out += [(p, False) for p in self._files]
        seen: set[Path] = set()
        return [(p, b) for p, b in out if not (p in seen or seen.add(p))]

    def entries(self) -> list[SceneEntry]:
        """Every scene, in order (built-in first); a repeated id is unavailable after its first file."""
        out, first = [], {}
        for path, builtin in self._paths():
            e = self._entry(path, builtin)
            if e.id in first:
                e = SceneEntry(e.id, e.path, e.title, e.description, e.install, builtin,
                               f"duplicate id {e.id!r}: {first[e.id]} has it too; give this scene another id",
                               first[e.id])
            else:
                first[e.id] = path
            out.append(e)
        return out

    def ids(self) -> list[str]:
        """The ids of the available scenes, sorted."""
        return sorted(e.id for e in self.entries() if e.available)

    def entry(self, scene_id: str) -> SceneEntry:
        for e in self.entries():
            if e.id == scene_id and e.duplicate_of is None:
                return e
        raise SceneError(f"unknown scene {scene_id!r}; allowed: {', '.join(self.ids())}")

    def load(self, scene_id: str):
        """The scene ``scene_id`` (SceneError: unknown, or unavailable and why)."""
        e = self.entry(scene_id)
        if e.problem is not None:
            hint = f"\nto make it available: {e.install}" if e.install else ""
            raise SceneError(f"scene {scene_id!r} is unavailable:\n{e.problem}{hint}")
        return self._load(e.path)

    # ------------------------------------------------------------------ one file
    def _entry(self, path: Path, builtin: bool) -> SceneEntry:
        try:
            st = path.stat()
            stamp = (st.st_mtime_ns, st.st_size)
        except OSError:
            stamp = (0, -1)
        with self._lock:
            hit = self._cache.get(path)
        if hit is not None and hit[0] == stamp:
            return hit[1]
        entry = self._build(path, builtin)
        with self._lock:
            self._cache[path] = (stamp, entry)
        return entry

    def _build(self, path: Path, builtin: bool) -> SceneEntry:
        try:
            data = self._read(path)
        except SceneError as exc:
            return SceneEntry(path.stem, path, path.stem, "", "", builtin, str(exc))
        sid = data.get("id") if isinstance(data.get("id"), str) else path.stem
        text = {k: data.get(k) if isinstance(data.get(k), str) else "" for k in ("title", "description", "install")}
        problem = None
        try:
            rig = Rig(self._load(path), str(path))
            rig.build_constraints()
        except SceneError as exc:
            problem = str(exc)
        return SceneEntry(sid, path, text["title"] or sid, " ".join(text["description"].split()), text["install"],
                          builtin, problem)
