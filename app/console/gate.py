"""What a browser may send to a console, checked before viser sees it.

The web server relays each console's websocket (``app.web.consoles``) and asks the console
about every client -> server message (``Console.admit``). Messages are viser's msgpack maps
``{"type": ..., fields}``. A watch view passes only the camera of the viewer (viser keeps one
per client; it changes nothing in the session); an operator view also passes what its panel
and gizmos send: widget values, held buttons, gizmo drags, command-palette commands (the
presence key). Every other message (viser's share
tunnel, file uploads, clicks, pointer events, anything unknown) is dropped for both.

A passed message is validated like an API body: its fields have the types viser declares,
and every number is finite; a message that is not is refused with a reason, and the relay
closes that connection (no browser sends one).
"""

from __future__ import annotations

import sys
from typing import Annotated, Any

import msgspec

MAX_MESSAGE_BYTES = 64 * 1024  # the largest message a browser sends is a GUI text value

Finite = Annotated[float, msgspec.Meta(ge=-sys.float_info.max, le=sys.float_info.max)]  # no NaN, no infinity
Vec3 = tuple[Finite, Finite, Finite]
Quat = tuple[Finite, Finite, Finite, Finite]


class _Envelope(msgspec.Struct):
    type: str


class ViewerCameraMessage(msgspec.Struct):
    wxyz: Quat
    position: Vec3
    fov: Finite
    near: Finite
    far: Finite
    image_height: int
    image_width: int
    look_at: Vec3
    up_direction: Vec3


class GuiUpdateMessage(msgspec.Struct):
    uuid: str
    updates: dict[str, Any]


class GuiButtonHoldMessage(msgspec.Struct):
    uuid: str
    frequency: Finite


class TransformControlsUpdateMessage(msgspec.Struct):
    name: str
    wxyz: Quat
    position: Vec3
    owner: str = ""


class CommandTriggerMessage(msgspec.Struct):
    uuid: str


class TransformControlsDragStartMessage(msgspec.Struct):
    name: str
    owner: str = ""


class TransformControlsDragEndMessage(msgspec.Struct):
    name: str
    owner: str = ""


WATCH = (ViewerCameraMessage,)
OPERATE = (ViewerCameraMessage, GuiUpdateMessage, GuiButtonHoldMessage, TransformControlsUpdateMessage,
           TransformControlsDragStartMessage, TransformControlsDragEndMessage, CommandTriggerMessage)
GUI_PROPERTIES = {"value"}  # a widget's other properties (disabled, label, ...) are the server's


def _finite(x: Any) -> bool:
    if isinstance(x, float):
        return x == x and abs(x) != float("inf")
    if isinstance(x, (list, tuple)):
        return all(_finite(v) for v in x)
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    return True


class Gate:
    """The admission of one console's client messages (``read_only``: a watch view)."""

    def __init__(self, read_only: bool):
        self.read_only = read_only
        self._decoders = {cls.__name__: msgspec.msgpack.Decoder(cls) for cls in (WATCH if read_only else OPERATE)}
        self._envelope = msgspec.msgpack.Decoder(_Envelope)
        self.dropped: dict[str, int] = {}  # message type -> messages dropped

    def admit(self, raw: bytes | str) -> tuple[bool, str | None]:
        """(pass ``raw`` on to viser, reason to close the connection or None)."""
        if not isinstance(raw, bytes):
            return False, "text frames are not part of the viser protocol"
        if len(raw) > MAX_MESSAGE_BYTES:
            return False, f"message of {len(raw)} bytes; allowed: at most {MAX_MESSAGE_BYTES}"
        try:
            kind = self._envelope.decode(raw).type
        except (msgspec.ValidationError, msgspec.DecodeError):
            return False, "not a viser message (a msgpack map with a string 'type')"
        decoder = self._decoders.get(kind)
        if decoder is None:
            self.dropped[kind] = self.dropped.get(kind, 0) + 1
            return False, None
        try:
            msg = decoder.decode(raw)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            text = str(exc)
            if "Expected `float` >=" in text or "Expected `float` <=" in text:
                text = "expected a finite number" + text[text.index(" - at "):]
            return False, f"{kind}: {text}"[:120]
        if isinstance(msg, GuiUpdateMessage):
            extra = set(msg.updates) - GUI_PROPERTIES
            if extra:
                return False, (f"{kind}.updates: only {', '.join(sorted(GUI_PROPERTIES))} may change, "
                               f"got {sorted(extra)}")
            if not _finite(msg.updates):
                return False, f"{kind}.updates: every number must be finite"
        return True, None
