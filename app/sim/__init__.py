"""The simulation: scene files, building a scene's robots and constraints, the Session that
steps them deterministically, commands, typed snapshots, checkpoints and recordings.

No threads of its own, no I/O but reading scene files and writing recordings, no UI.
"""
