"""The errors of pitwall_client. Every message says what went wrong and what to do about it.

All derive from :class:`PitwallError`, so ``except pitwall_client.PitwallError`` catches them all.
"""

from __future__ import annotations


class PitwallError(Exception):
    """Base class of every error this package raises."""


class ConnectError(PitwallError):
    """The Zenoh session could not be opened, or no server answered for the race in time
    (protocol.md §3.1 steps 1-2)."""


class ProtocolError(PitwallError):
    """The server answered something the protocol does not allow: another race id, a reply
    about another car, a period that is not a period (protocol.md §3.1, §8.5)."""


class DecodeError(ProtocolError):
    """A payload is not a valid message of its kind (protocol.md §1.3, §8.1). The text has the
    same shape as the server's: ``decoding <kind>: <why>``."""

    def __init__(self, kind: str, why: str) -> None:
        self.kind = kind
        self.why = why
        super().__init__(f"decoding {kind}: {why}")


class JoinRefused(PitwallError):
    """The server refused to give us the car (protocol.md §3.3). ``reason`` is the server's
    exact text, e.g. ``car strict needs a credential: give the agent --credential strict=SECRET``."""

    def __init__(self, car: str, reason: str) -> None:
        self.car = car
        self.reason = reason
        super().__init__(f"the server refused car {car}: {reason}")


class CommandError(PitwallError, ValueError):
    """A command the controller produced is outside what the protocol accepts (protocol.md
    §4.2, §8.2). Raised before anything is sent; ``field`` and ``value`` say what was wrong."""

    def __init__(self, field: str, value: object, why: str) -> None:
        self.field = field
        self.value = value
        super().__init__(f"{field} = {value!r} {why}")


class ServerGone(PitwallError):
    """No router has been connected for a while: the server went away (protocol.md §9, exit
    status 3 in :func:`pitwall_client.run`)."""


class LaunchError(PitwallError):
    """Starting the server or agent processes failed (``pitwall_client.launch``)."""


__all__ = [
    "PitwallError",
    "ConnectError",
    "ProtocolError",
    "DecodeError",
    "JoinRefused",
    "CommandError",
    "ServerGone",
    "LaunchError",
]
