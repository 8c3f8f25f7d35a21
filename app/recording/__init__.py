"""Recordings: the format (``ros2`` messages on ``channels``, MCAP by ``writer`` / ``reader``,
the input log of ``events``), the recorder of a served loop (``recorder``), a recording of a
session stepped in this thread (``stepped``), replay (``replay``, ``playback``) and the
bit-for-bit check (``check``)."""
