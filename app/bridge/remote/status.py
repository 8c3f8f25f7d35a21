"""What a session tells about its remote arms and masters: one record per link, and the operator's requests.

The contract between the link that drives real arms (``app.bridge.remote``) and what shows it (the
console's status panel, ``GET /api/sessions/{id}``, the Enable and Home buttons). A live session with
remote robots carries an object of the ``RemoteLinks`` protocol (``LiveSession.remote``); others carry None.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, Protocol

LinkKind = Literal["arm", "master"]
OPERATOR_REQUESTS = ("enable", "home")
"""The state commands an operator may ask for from the console or the API (sent by no one else)."""


@dataclass(frozen=True)
class LinkStatus:
    """One remote arm or master, as the console and the API show it.

    ``name``: the scene's robot (arm) or master; ``transport``: ``ros1`` or ``ros2``; ``namespace``: the
    CRTK namespace (``/PSM1``). ``operating_state`` and ``homed``: the arm's last ``operating_state``
    (None for a master, or before the first). ``rate_hz``: the measurement rate (1 / the median stamp
    interval); ``age_s``: the age of the last good measurement (None before the first). ``holding``: why
    the arm holds, or why the master does not drive (None while it does). ``setpoint``: an arm's last
    ``servo_jp`` sent (rad or m per joint; None before the first), drawn as a ghost. ``force_saturated``:
    a master's force is at its bound (None for an arm).
    """

    name: str
    kind: LinkKind
    transport: str
    namespace: str
    operating_state: str | None
    homed: bool | None
    rate_hz: float
    age_s: float | None
    holding: str | None
    setpoint: tuple[float, ...] | None = None
    force_saturated: bool | None = None

    def to_json(self) -> dict:
        out = asdict(self)
        out["setpoint"] = None if self.setpoint is None else list(self.setpoint)
        return out


class RemoteLinks(Protocol):
    """A session's remote arms and masters."""

    def statuses(self) -> list[LinkStatus]:
        """Every link's status now, arms first, in the scene's order."""
        ...

    def request_state(self, name: str, command: str) -> None:
        """Send the operator's ``command`` (one of ``OPERATOR_REQUESTS``) to the arm ``name``.

        Raises ValueError naming the arm or the command and what is allowed; nothing is sent then.
        """
        ...
