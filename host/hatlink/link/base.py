"""The transport interface: what a link needs from a radio, a port or a file.

A :class:`Transport` moves raw bytes and nothing else.  It knows how to
connect, yields the byte chunks it receives (each stamped with the host's
receive time), writes bytes, and closes.  Everything above the bytes (frame
decoding, link state, reconnecting with backoff, capture recording) belongs
to :class:`hatlink.link.hat.AsyncHat`, so a new transport is small.

How a transport reports trouble:

* ``connect()`` raises :class:`~hatlink.errors.LinkError` for something that
  cannot work as asked (no such port, no Bluetooth adapter, device not found
  within the timeout).  Any other exception, or :class:`LinkLost`, is taken as
  transient and retried with backoff.
* ``chunks()`` raises :class:`LinkLost` (or any ``OSError``) when the
  connection drops.  If it simply ends, the source is finished (a replayed
  file reached its end, the virtual hat's process exited): for a transport
  with ``finite = True`` the link then closes; otherwise an end is treated as
  a loss and the link reconnects.

"""

from __future__ import annotations

import abc
import logging
import math
import time
from pathlib import Path
from typing import Any, AsyncIterator, Callable, ClassVar, Mapping, NamedTuple

from ..errors import HatlinkError, LinkError

log = logging.getLogger(__name__)


class Chunk(NamedTuple):
    """Bytes as received, with the host's receive time (Unix epoch seconds)."""

    host_time_s: float
    data: bytes


class LinkLost(HatlinkError):
    """Raised by a transport when its connection dropped (transient: the link reconnects)."""


def now_s() -> float:
    """Host receive time: Unix epoch seconds (``time.time()``)."""
    return time.time()


OptionParser = Callable[[str], Any]


def parse_speed(text: str) -> float:
    """A replay speed: ``max`` (or ``inf``) → inf, as fast as possible; else a factor > 0 (1 = real time)."""
    t = str(text).strip().lower()
    if t in ("max", "inf"):
        return math.inf
    try:
        v = float(t)
    except ValueError:
        raise ValueError(f"speed {text!r} is not a number; use a factor such as 1 (real time) or max") from None
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"speed {text!r} must be a factor above 0 (1 = real time) or max")
    return v


def parse_bool(text: str) -> bool:
    """Parse a URL option as a boolean: 1/0, true/false, yes/no, on/off."""
    t = str(text).strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"{text!r} is not a boolean (use 1 or 0)")


class Transport(abc.ABC):
    """Abstract byte transport behind a ``scheme:`` URL.

    Subclasses set :attr:`scheme` and :attr:`options` (option name → parser
    of its text value; values may also arrive already typed as keyword
    arguments) and implement the four coroutines.  The constructor must not
    do I/O; ``connect()`` does.

    Parameters
    ----------
    target:
        The URL after ``scheme:`` without the query (a port, a name, a path).
    **options:
        Transport options from the URL query or from keyword arguments of
        :func:`hatlink.open`; unknown names raise :class:`LinkError`.
    """

    #: URL scheme, e.g. ``"serial"``; also the transport name stored in captures.
    scheme: ClassVar[str] = ""
    #: Option name → parser (text → value).  ``parse_options`` applies them.
    options: ClassVar[Mapping[str, OptionParser]] = {}
    #: Option defaults (already parsed values).
    defaults: ClassVar[Mapping[str, Any]] = {}
    #: True when the source can end for good (a file, a finished process).
    finite: ClassVar[bool] = False
    #: False for a source that replays old bytes as fast as it can: the link
    #: then does not treat the age of frames as meaningful.
    realtime: bool = True
    #: The capture file a recorded source plays (``replay:``), or None.
    capture_path: Path | None = None
    #: Why a source that ended failed (e.g. the virtual hat crashed), or None if it did not.
    failure: str | None = None
    #: What a ``connect()`` in progress is waiting for (e.g. the Bluetooth
    #: adapter), or None; the link quotes it if its own timeout ends the wait.
    waiting: str | None = None

    # Optional facts a transport may have; those that have them override these.
    @property
    def time_origin_s(self) -> float | None:
        """Host time (Unix s) of the source's own time 0 (the virtual hat's start), or None."""
        return None

    @property
    def motion(self) -> Any:
        """The scripted head motion a simulated source follows (``sim:``), or None."""
        return None

    def __init__(self, target: str, **options: Any) -> None:
        self.target = target
        self.opts: dict[str, Any] = self.parse_options(options)
        #: Facts about the connected device (name, address, port, …), filled
        #: by ``connect()``; stored in capture headers.
        self.device_info: dict[str, Any] = {}
        #: Events the source reported while running (the virtual hat's), as dicts.
        self.events: list[dict[str, Any]] = []

    @classmethod
    def parse_options(cls, options: Mapping[str, Any]) -> dict[str, Any]:
        """Check and convert options; raise :class:`LinkError` for unknown or bad ones."""
        out = dict(cls.defaults)
        for key, value in options.items():
            parser = cls.options.get(key)
            if parser is None:
                known = ", ".join(sorted(cls.options)) or "none"
                raise LinkError(f"unknown option {key!r} for {cls.scheme}: links (known options: {known})")
            if isinstance(value, str):
                try:
                    value = parser(value)
                except (TypeError, ValueError) as e:
                    raise LinkError(f"bad value {value!r} for option {key!r} of {cls.scheme}: links: {e}") from None
            out[key] = value
        return out

    @property
    def url(self) -> str:
        return f"{self.scheme}:{self.target}"

    @abc.abstractmethod
    async def connect(self) -> None:
        """Open the connection; fill :attr:`device_info`.

        Raise :class:`LinkError` for a cause that retrying cannot fix, anything
        else for a transient failure.
        """

    @abc.abstractmethod
    def chunks(self) -> AsyncIterator[Chunk]:
        """Async iterator of received chunks (usually an ``async def`` generator).

        Raise :class:`LinkLost` or ``OSError`` when the connection drops; end
        normally when a finite source is finished.
        """

    @abc.abstractmethod
    async def write(self, data: bytes) -> None:
        """Send bytes to the hat (a command line).  Raise :class:`LinkLost` if not connected."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Release the connection.  Must be safe to call more than once and after a loss."""

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.url}>"
