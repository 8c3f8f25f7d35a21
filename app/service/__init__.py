"""Serving sessions: the registry of live sessions with their tokens and share links, session
configurations (overrides), and the composition of ``vfi-teleop serve``."""
