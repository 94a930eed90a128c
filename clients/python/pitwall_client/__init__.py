"""pitwall_client: race a Python controller in a pitwall race over Zenoh.

Written from the wire protocol, docs/protocol.md (sections cited as "protocol.md §N").

    import pitwall_client as pc
    race = pc.connect(race="ID", endpoint="tcp/127.0.0.1:7447")
    car = race.claim("py")
    race.start()
    tick = race.next_tick()
    car.send(tick, 0.3, 0.0)

or, with a callback, ``pc.run(controller, race="ID", car="py", endpoint=...)``. A car with a
lidar gets its scan in its ticks: ``tick.cars["py"].scan`` (``me.scan`` in a controller).
"""

from .client import Car, Controller, Race, connect, drive, run
from .errors import (CommandError, ConnectError, DecodeError, JoinRefused, LaunchError, PitwallError,
                     ProtocolError, ServerGone)
from .messages import CarSlot, CarState, Event, LidarInfo, Obstacle, RaceInfo, Scan, Tick, decode_scan
from .track import Projection, Track, TrackError

__version__ = "0.1.0"

EXIT_OK = 0
"""Race over, or the car finished or retired (protocol.md §8.5)."""
EXIT_ERROR = 1
"""Any error."""
EXIT_SERVER_GONE = 3
"""The server went away before the end of the race."""

__all__ = [
    "connect", "run", "drive", "Race", "Car", "Controller",
    "RaceInfo", "CarSlot", "LidarInfo", "Obstacle", "Tick", "CarState", "Event", "Scan", "decode_scan",
    "Track", "Projection", "TrackError",
    "PitwallError", "ConnectError", "ProtocolError", "DecodeError", "JoinRefused", "CommandError",
    "ServerGone", "LaunchError",
    "EXIT_OK", "EXIT_ERROR", "EXIT_SERVER_GONE",
]
