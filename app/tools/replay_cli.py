"""``vfi-teleop replay`` and ``vfi-teleop export``: a recording served, checked or written out.

``replay FILE.mcap [--check]``; ``export FILE.mcap --csv DIR`` or ``export FILE.mcap...
--lerobot DIR``.
"""

from __future__ import annotations

import sys
import threading

from ..sim.errors import InputError, SceneError


def check(path: str) -> int:
    """Re-simulate and compare: 0 when bit for bit the same, 1 with the first difference."""
    from ..recording.check import check_recording

    result = check_recording(path)
    print(result.text(path))
    return 0 if result.ok else 1


def serve_replay(path: str, host: str, port: int, ready: threading.Event | None = None,
                 stop: threading.Event | None = None) -> int:
    """Serve the replay console of ``path`` until interrupted (or ``stop`` is set)."""
    from ..console import Console
    from ..recording.playback import ReplayLoop

    loop = ReplayLoop.open(path)
    console = Console(loop, host=host, port=port, timeline=loop)
    truncated = loop.run.file.truncated
    images = len(loop.run.image_steps)
    print(f"replay of {path}: {loop.end_time - loop.start_time:.2f} s of scene {loop.scene.id!r}"
          + (f", {images} endoscope images (ReplayLoop.latest_image)" if images else "")
          + (f" (truncated: {truncated})" if truncated else ""))
    print(f"console: {console.url}")
    sys.stdout.flush()
    if ready is not None:
        ready.set()
    try:
        (stop or threading.Event()).wait()
    except KeyboardInterrupt:
        pass
    finally:
        console.stop()
    return 0


def export(path: str, out: str) -> int:
    from .export import export_csv

    files = export_csv(path, out)
    print(f"wrote {len(files) - 1} CSV files (one per channel) and metadata.json in {out}")
    return 0


def export_lerobot(paths: list[str], out: str, task: str | None, fps: int | None = None) -> int:
    from ..learn.lerobot_export import export_lerobot as write

    folder = write(paths, out, task, fps)
    print(f"wrote a LeRobot dataset of {len(paths)} episode(s) in {folder}")
    return 0


def run(args) -> int:
    """The replay and export commands; a bad file: exit 2 and one line saying why."""
    try:
        if args.command == "export":
            if args.lerobot is not None:
                return export_lerobot(args.path, args.lerobot, args.task, args.fps)
            if len(args.path) != 1:
                print("vfi-teleop export: --csv exports one file at a time", file=sys.stderr)
                return 2
            return export(args.path[0], args.csv)
        if args.check:
            return check(args.path)
        return serve_replay(args.path, args.host, args.port)
    except (InputError, SceneError) as exc:
        print(f"vfi-teleop {args.command}: {exc}", file=sys.stderr)
        return 2
