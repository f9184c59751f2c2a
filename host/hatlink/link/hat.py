"""A hat link: transport + decoder + state + reconnect + capture recording.

:class:`AsyncHat` is the asyncio API, :class:`Hat` the thread-backed sync
API around it.  Both are made by :func:`hatlink.open` / :func:`hatlink.aopen`.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, AsyncIterator, Iterator

from ..errors import CaptureError, HatlinkError, LinkError
from ..protocol import DecoderStats, Frame, Status, StreamDecoder, split_packets
from .base import Chunk, LinkLost, Transport, now_s
from .backoff import Backoff

if TYPE_CHECKING:
    from ..capture import CaptureWriter

log = logging.getLogger(__name__)

CONNECTING = "connecting"
CONNECTED = "connected"
LOST = "lost"
CLOSED = "closed"
STATES = (CONNECTING, CONNECTED, LOST, CLOSED)

#: A reply (all its parts joined) is cut at this many bytes: a hat that
#: never ends its reply cannot grow the host's memory.
REPLY_MAX_BYTES = 4096
#: Complete replies kept for :meth:`AsyncHat.ask`; when a hat sends more
#: that nobody asked for, the oldest are dropped (and counted).
REPLY_QUEUE = 16


@dataclass
class LinkStats:
    """Link counters plus the decoder's counters (``decoder``)."""

    state: str = CONNECTING
    connects: int = 0  #: successful connections (1 after the first)
    losses: int = 0  #: connections that dropped
    connect_failures: int = 0  #: connection attempts that failed (a ble: link's wait for its adapter is one)
    bytes_received: int = 0
    chunks_received: int = 0
    queue_overflows: int = 0  #: frames dropped because an iterator did not keep up
    replies_dropped: int = 0  #: replies dropped unread (over REPLY_QUEUE) or cut at REPLY_MAX_BYTES
    last_frame_age_s: float = math.inf  #: seconds since the newest orientation frame
    decoder: DecoderStats = field(default_factory=DecoderStats)

    def as_dict(self) -> dict[str, Any]:
        """Flat dict: link counters, then the decoder's counters prefixed ``decoder_``."""
        d = asdict(self)
        dec = d.pop("decoder")
        d.update({f"decoder_{k}": v for k, v in dec.items()})
        return d


class AsyncHat:
    """An open hat link for asyncio code.

    ``async with hatlink.aopen(url) as hat: async for frame in hat: ...``

    Frames are decoded as they arrive.  After a transient loss the link
    reconnects by itself with exponential backoff; iteration just waits.
    Iteration ends when the hat is closed or a finite source (a replay) ends.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        connect_timeout_s: float | None = None,
        backoff_initial_s: float = 0.25,
        backoff_max_s: float = 5.0,
        backoff_factor: float = 2.0,
        reconnect: bool = True,
        record: str | None = None,
        record_overwrite: bool = False,
        record_extra: dict[str, Any] | None = None,
        queue_size: int = 1024,
    ) -> None:
        self.transport = transport
        self.url = transport.url
        self.connect_timeout_s = connect_timeout_s
        self.backoff = Backoff(backoff_initial_s, backoff_max_s, backoff_factor)
        self.reconnect = reconnect
        self.record_path = record
        self.record_overwrite = record_overwrite
        #: extra header entries of the capture (e.g. a demo's script)
        self.record_extra = dict(record_extra or {})
        self.decoder = StreamDecoder()
        self._stats = LinkStats(decoder=self.decoder.stats)
        self._state = CONNECTING
        # (frame, monotonic receive time, host receive time), replaced as one
        # object so readers in other threads never see a mix of two frames.
        self._newest: tuple[Frame | None, float, float] = (None, -math.inf, math.nan)
        self._last_chunk_t = math.nan  # the newest recorded chunk's host time (s), for link events
        self._status: Status | None = None
        self._queue_size = queue_size
        self._subscribers: list[collections.deque[tuple[float, Frame] | None]] = []
        # Buffers frames from start() on for the first iterator (so none are
        # missed between connecting and iterating); unclaimed, it overflows silently.
        self._first_q: collections.deque[tuple[float, Frame] | None] | None = None
        self._first_claimed = False
        self._wakeup: asyncio.Event | None = None
        self._reply_parts: list[bytes] = []
        self._reply_len = 0  # bytes in _reply_parts
        self._reply_cut = False  # the reply being joined went over REPLY_MAX_BYTES
        self._replies: asyncio.Queue[str] | None = None
        self._task: asyncio.Task[None] | None = None
        self._connected: asyncio.Event | None = None
        self._first_error: BaseException | None = None
        self._caller_waits = True
        self._writer: CaptureWriter | None = None  # made on the first connection
        self._closing = False
        #: Called (from the link's event loop) with each new state.
        self.on_state: list[Any] = []
        #: Called (from the link's event loop) with (host_time_s, frame) for each frame.
        self.on_frame: list[Any] = []

    # ----- public state -------------------------------------------------
    @property
    def state(self) -> str:
        """'connecting', 'connected', 'lost' (reconnecting) or 'closed'."""
        return self._state

    @property
    def status(self) -> Status | None:
        """The newest :class:`~hatlink.protocol.Status` frame, or None."""
        return self._status

    @property
    def error(self) -> BaseException | None:
        """The error that closed the link before it ever connected, or None.

        ``start(wait=True)`` raises it; with ``wait=False`` look here once
        :attr:`state` is ``"closed"``.
        """
        return self._first_error

    @property
    def device_info(self) -> dict[str, Any]:
        return dict(self.transport.device_info)

    @property
    def stats(self) -> LinkStats:
        """A snapshot of the link and decoder counters."""
        s = LinkStats(**{k: getattr(self._stats, k) for k in LinkStats.__dataclass_fields__ if k != "decoder"})
        s.decoder = DecoderStats(**self.decoder.stats.as_dict())
        s.state = self._state
        s.last_frame_age_s = self.latest()[1]
        return s

    def latest(self) -> tuple[Frame | None, float]:
        """(newest orientation frame or None, its age in seconds; inf if none yet)."""
        frame, mono, _ = self._newest
        if frame is None:
            return None, math.inf
        return frame, max(0.0, time.monotonic() - mono)

    def latest_timed(self) -> tuple[float, Frame | None]:
        """(host receive time in Unix s of the newest frame, the frame)."""
        frame, _, host = self._newest
        return host, frame

    # ----- lifecycle ----------------------------------------------------
    async def start(self, wait: bool = True) -> "AsyncHat":
        """Start the link task; with ``wait``, return once connected.

        Raises :class:`LinkError` if the first connection cannot work (or does
        not succeed within ``connect_timeout_s``).
        """
        if self._task is None:
            # whoever waits gets the first connection's error raised; only a
            # caller who does not wait needs it logged as well
            self._caller_waits = wait
            if self.record_path is not None:
                self._check_record_path(self.record_path)
            self._connected = asyncio.Event()
            self._wakeup = asyncio.Event()
            self._replies = asyncio.Queue(REPLY_QUEUE)
            self._first_q = collections.deque()
            self._subscribers.append(self._first_q)
            self._task = asyncio.get_running_loop().create_task(self._run(), name=f"hatlink {self.url}")
        if wait:
            assert self._connected is not None  # made with the task above
            waiter = asyncio.ensure_future(self._connected.wait())
            try:
                await asyncio.wait({waiter, self._task}, return_when=asyncio.FIRST_COMPLETED)
            finally:  # also when the caller is cancelled (Ctrl-C) while the link connects
                waiter.cancel()
            if self._first_error is not None:
                err = self._first_error
                await self.aclose()
                raise err
        return self

    def _check_record_path(self, path: str) -> None:
        """Refuse a capture path that exists (unless record_overwrite) or that the link reads from."""
        from pathlib import Path

        from ..capture import same_file

        src = self.transport.capture_path
        if src is not None and same_file(src, path):
            raise CaptureError(
                f"{path} is the capture {self.url} reads; recording into it would destroy it. "
                "Choose another file name"
            )
        if not self.record_overwrite and Path(path).exists():
            raise CaptureError(f"{path} exists; choose another file name or pass record_overwrite=True")

    async def __aenter__(self) -> "AsyncHat":
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        """Close the link (idempotent)."""
        self._closing = True
        task, self._task = self._task, None
        if task is not None and not task.done():
            task.cancel()
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass
        try:
            await self.transport.close()
        except Exception as e:  # closing must not fail the user's program
            log.debug("%s: error while closing: %s", self.url, e)
        self._set_state(CLOSED)
        if self._writer is not None:
            self._writer.close()

    close = aclose

    async def wait_connected(self, timeout_s: float | None = None) -> bool:
        """Wait until connected; False on timeout or when the link is closed."""
        assert self._connected is not None, "start() the link first"
        if self._state == CONNECTED:
            return True
        try:
            await asyncio.wait_for(self._connected.wait(), timeout_s)
        except asyncio.TimeoutError:
            return False
        return self._state == CONNECTED

    # ----- sending --------------------------------------------------------
    async def send(self, text: str | bytes) -> None:
        """Send a command line to the hat (a newline is added if missing).

        Raises :class:`LinkError` if the link is not connected now.
        """
        data = text.encode() if isinstance(text, str) else bytes(text)
        if not data.endswith(b"\n"):
            data += b"\n"
        if self._state != CONNECTED:
            raise LinkError(f"{self.url} is {self._state}; cannot send {data!r} now (retry when connected)")
        try:
            await self.transport.write(data)
        except (LinkLost, OSError) as e:
            raise LinkError(f"{self.url}: sending failed ({e}); retry when connected") from None

    async def ask(self, text: str, timeout_s: float = 2.0) -> str:
        """Send a command and return the hat's joined reply text."""
        assert self._replies is not None, "start() the link first"
        while not self._replies.empty():
            self._replies.get_nowait()
        await self.send(text)
        try:
            return await asyncio.wait_for(self._replies.get(), timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{self.url}: no reply to {text!r} within {timeout_s} s") from None

    # ----- iteration --------------------------------------------------------
    def _subscribe(self) -> collections.deque[tuple[float, Frame] | None]:
        if self._first_q is not None and not self._first_claimed:
            self._first_claimed = True
            return self._first_q
        q: collections.deque[tuple[float, Frame] | None] = collections.deque()
        self._subscribers.append(q)
        return q

    async def timed(self, idle_timeout_s: float | None = None) -> AsyncIterator[tuple[float, Frame] | None]:
        """Async iterator of (host_time_s, frame).  With ``idle_timeout_s``,
        yields None whenever no frame arrived for that long (so a control
        loop can stop the robot); it ends when the link closes."""
        if self._task is None:
            await self.start()
        q = self._subscribe()
        assert self._wakeup is not None
        try:
            while True:
                while q:
                    item = q.popleft()
                    if item is None:
                        return
                    yield item
                if self._state == CLOSED:
                    return
                self._wakeup.clear()
                try:
                    await asyncio.wait_for(self._wakeup.wait(), idle_timeout_s)
                except asyncio.TimeoutError:
                    if not q:
                        yield None
        finally:
            if q in self._subscribers:
                self._subscribers.remove(q)

    async def frames(self, idle_timeout_s: float | None = None) -> AsyncIterator[Frame | None]:
        """Async iterator of frames (None on idle timeout, see :meth:`timed`)."""
        async for item in self.timed(idle_timeout_s):
            yield None if item is None else item[1]

    def __aiter__(self) -> AsyncIterator[Frame]:
        return self.frames()  # type: ignore[return-value]

    # ----- the link task ------------------------------------------------------
    def _set_state(self, state: str) -> None:
        if state == self._state:
            return
        log.info("%s: %s -> %s", self.url, self._state, state)
        self._state = state
        self._stats.state = state
        for cb in list(self.on_state):
            try:
                cb(state)
            except Exception:
                log.exception("state callback failed")
        if state == CLOSED:
            for q in self._subscribers:
                q.append(None)
            if self._connected is not None:
                self._connected.set()
        if self._wakeup is not None:
            self._wakeup.set()

    def _event(self, name: str, **info: Any) -> None:
        if self._writer is not None:
            self._writer.write_event(self._event_time_s(), name, self.transport.scheme, **info)

    def _event_time_s(self) -> float:
        """When a link event happened, on the chunks' clock (Unix s).

        A live link: now.  A source that runs faster than real time (``sim:``
        or ``replay:`` at ``speed=max``) stamps its chunks with its own clock,
        so its events take the newest chunk's time (its time origin before the
        first): an ``end`` then sits after the last frame, not seconds before it.
        """
        if not self.transport.realtime:
            newest = self._last_chunk_t
            if newest == newest:
                return newest
            if self.transport.time_origin_s is not None:
                return self.transport.time_origin_s
        return now_s()

    @property
    def recording(self) -> bool:
        """True while frames are being written to a capture (``record=``)."""
        return self._writer is not None

    def record_event(self, host_time_s: float, name: str, **info: Any) -> None:
        """Write an event of the caller's (e.g. a session's decisions) into the capture.

        ``host_time_s`` is on the chunks' clock (Unix s); ``info`` must be
        JSON values.  Does nothing when the link is not recording.
        """
        if self._writer is not None:
            self._writer.write_event(host_time_s, name, self.transport.scheme, **info)

    def _open_writer(self) -> None:
        if self.record_path is None or self._writer is not None:
            return
        from .. import __version__
        from ..capture import CaptureHeader, CaptureWriter

        header = CaptureHeader(
            url=self.url, transport=self.transport.scheme, device=dict(self.transport.device_info),
            hatlink_version=__version__, extra=dict(self.record_extra),
        )
        self._writer = CaptureWriter(self.record_path, header, overwrite=self.record_overwrite)

    async def _connect_once(self) -> None:
        self._set_state(CONNECTING if self._stats.connects == 0 else LOST)
        await self.transport.connect()
        self.decoder.reset()
        self._reply_parts.clear()
        self._reply_len = 0
        self._reply_cut = False
        self._stats.connects += 1
        self._open_writer()
        self._event("connected", device=dict(self.transport.device_info))
        self.backoff.reset()
        self._set_state(CONNECTED)
        assert self._connected is not None
        self._connected.set()

    def _on_chunk(self, chunk: Chunk) -> None:
        data = chunk.data
        self._stats.bytes_received += len(data)
        self._stats.chunks_received += 1
        if self._writer is not None:  # opened at the connection, before its first chunk
            self._last_chunk_t = chunk.host_time_s  # only events in a capture need it
            self._writer.write(chunk.host_time_s, data, self.transport.scheme)
        mono = time.monotonic()
        got = split_packets(self.decoder.feed(data))
        for p in got.frames:
            self._newest = (p, mono, chunk.host_time_s)
            item = (chunk.host_time_s, p)
            for cb in self.on_frame:
                cb(item)
            for q in self._subscribers:
                if len(q) >= self._queue_size:
                    q.popleft()
                    if q is not self._first_q or self._first_claimed:
                        self._stats.queue_overflows += 1
                q.append(item)
        if got.status:
            self._status = got.status[-1]
        for r in got.replies:
            self._on_reply(r.text, r.more)
        if self._wakeup is not None:
            self._wakeup.set()

    def _on_reply(self, text: bytes, more: bool) -> None:
        """Join reply parts; queue a complete reply for ask() (both bounded)."""
        room = REPLY_MAX_BYTES - self._reply_len
        if len(text) > room:
            self._reply_cut = True
            text = text[: max(room, 0)]
        if text:
            self._reply_parts.append(text)
            self._reply_len += len(text)
        if more:
            return
        if self._reply_cut:
            log.warning("%s: a reply longer than %d bytes was cut there", self.url, REPLY_MAX_BYTES)
            self._stats.replies_dropped += 1
        joined = b"".join(self._reply_parts).decode(errors="replace")
        self._reply_parts.clear()
        self._reply_len = 0
        self._reply_cut = False
        q = self._replies
        assert q is not None
        if q.full():
            q.get_nowait()  # nobody asked for it: the oldest goes
            self._stats.replies_dropped += 1
        q.put_nowait(joined)

    async def _run(self) -> None:
        first = True
        last_error = ""
        deadline = None if self.connect_timeout_s is None else time.monotonic() + self.connect_timeout_s
        try:
            while not self._closing:
                # --- connect (with backoff) ---
                try:
                    if first and deadline is not None:
                        await asyncio.wait_for(self._connect_once(), max(0.0, deadline - time.monotonic()))
                    else:
                        await self._connect_once()
                except asyncio.CancelledError:
                    raise
                except LinkLost as e:
                    self._stats.connect_failures += 1
                    last_error = str(e)
                    log.warning("%s: connection attempt failed: %s", self.url, e)
                    await asyncio.sleep(self.backoff.next())
                    continue
                except (HatlinkError, asyncio.TimeoutError) as e:
                    self._stats.connect_failures += 1
                    if first:
                        if isinstance(e, asyncio.TimeoutError):
                            last_error = last_error or self.transport.waiting or ""
                            last = f" (last error: {last_error})" if last_error else ""
                            e = LinkError(f"{self.url}: no connection within {self.connect_timeout_s:g} s{last}")
                        self._first_error = e
                        (log.debug if self._caller_waits else log.error)("%s: %s", self.url, e)
                        self._set_state(CLOSED)
                        return
                    log.warning("%s: reconnect failed: %s", self.url, e)
                    await asyncio.sleep(self.backoff.next())
                    continue
                except Exception as e:  # transient: retry
                    self._stats.connect_failures += 1
                    last_error = f"{e}" or type(e).__name__
                    log.warning("%s: connection attempt failed: %s", self.url, e)
                    await asyncio.sleep(self.backoff.next())
                    continue
                first = False
                # --- receive until the source ends or drops ---
                ended = False
                try:
                    async for chunk in self.transport.chunks():
                        self._on_chunk(chunk)
                    ended = True
                except asyncio.CancelledError:
                    raise
                except (LinkLost, OSError, HatlinkError) as e:
                    log.warning("%s: link lost: %s", self.url, e)
                except Exception as e:  # a transport bug must not kill the user's loop
                    log.exception("%s: unexpected transport error: %s", self.url, e)
                try:
                    await self.transport.close()
                except Exception as e:
                    log.debug("%s: close after loss failed: %s", self.url, e)
                if ended and self.transport.finite:
                    self._event("end")
                    self._set_state(CLOSED)
                    return
                self._stats.losses += 1
                self._event("lost")
                if not self.reconnect:
                    self._set_state(CLOSED)
                    return
                self._set_state(LOST)
                await asyncio.sleep(self.backoff.next())
        finally:
            if self._state != CLOSED and not self._closing:
                self._set_state(CLOSED)


class Hat:
    """The sync, thread-backed hat link for ordinary robot scripts.

    ``with hatlink.open("ble:HAT-1A2B") as hat: frame, age_s = hat.latest()``

    An asyncio loop in a daemon thread runs an :class:`AsyncHat`; the
    methods here are safe to call from any thread.
    """

    def __init__(self, ahat: AsyncHat, *, wait: bool = True) -> None:
        self._ahat = ahat
        self._loop = asyncio.new_event_loop()
        self._cond = threading.Condition()
        self._frames: collections.deque[tuple[float, Frame]] = collections.deque(maxlen=ahat._queue_size)
        self._overflows = 0
        self._thread = threading.Thread(target=self._loop.run_forever, name=f"hatlink {ahat.url}", daemon=True)
        self._thread.start()
        self._closed = False
        try:
            self._call(self._start(wait))
        except BaseException:
            # Ctrl-C while connecting (waiting for an adapter, say): close the
            # link task and the transport first, so nothing is left open in BlueZ
            try:
                self._call(self._ahat.aclose(), 10.0)
            except BaseException as e:  # the first error matters more
                log.debug("%s: closing after a failed open: %s", ahat.url, e)
            self._stop_loop()
            raise

    async def _start(self, wait: bool) -> None:
        self._ahat.on_state.append(self._notify_state)
        self._ahat.on_frame.append(self._on_frame)
        await self._ahat.start(wait)

    def _on_frame(self, item: tuple[float, Frame]) -> None:
        with self._cond:
            if len(self._frames) == self._frames.maxlen:
                self._overflows += 1
            self._frames.append(item)
            self._cond.notify_all()

    def _notify_state(self, state: str) -> None:
        with self._cond:
            self._cond.notify_all()

    def _call(self, coro: Any, timeout: float | None = None) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self._loop).result(timeout)

    def _stop_loop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)
        if not self._thread.is_alive():
            self._loop.close()

    # ----- state -----
    @property
    def url(self) -> str:
        return self._ahat.url

    @property
    def state(self) -> str:
        """'connecting', 'connected', 'lost' (reconnecting) or 'closed'."""
        return self._ahat.state

    @property
    def stats(self) -> LinkStats:
        """Snapshot of link counters and the decoder's :class:`DecoderStats` (``.decoder``)."""
        s = self._ahat.stats
        s.queue_overflows += self._overflows
        return s

    @property
    def status(self) -> Status | None:
        """Newest Status frame from the hat (battery, sensor status, counters), or None."""
        return self._ahat.status

    @property
    def device_info(self) -> dict[str, Any]:
        return self._ahat.device_info

    @property
    def error(self) -> BaseException | None:
        """The error that closed the link before it connected (see ``wait=False``), or None."""
        return self._ahat.error

    def latest(self) -> tuple[Frame | None, float]:
        """(newest orientation frame or None, its age in seconds; inf if none yet)."""
        return self._ahat.latest()

    def latest_timed(self) -> tuple[float, Frame | None]:
        return self._ahat.latest_timed()

    def wait_connected(self, timeout_s: float | None = None) -> bool:
        """Block until connected; False on timeout or when closed."""
        end = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cond:
            while self.state != CONNECTED:
                if self.state == CLOSED:
                    return False
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(left if left is not None else 0.5)
        return True

    # ----- frames -----
    def timed(self, idle_timeout_s: float | None = None) -> Iterator[tuple[float, Frame] | None]:
        """Blocking iterator of (host_time_s, frame).

        The Hat buffers frames from the moment it was opened (up to
        ``queue_size`` frames; older ones are dropped and counted in
        ``stats.queue_overflows``), so the first iteration starts with the
        oldest frame still buffered, not with the next one to arrive; later
        iterations go on where the previous one stopped.  Use
        :meth:`latest` for the newest frame only.

        With ``idle_timeout_s``, yields None whenever no frame came for that
        long.  Ends when the link is closed or a finite source ends.  There is
        one frame buffer per Hat: use one iterator at a time.
        """
        while True:
            with self._cond:
                end = None if idle_timeout_s is None else time.monotonic() + idle_timeout_s
                while not self._frames:
                    if self.state == CLOSED:
                        return
                    left = None if end is None else end - time.monotonic()
                    if left is not None and left <= 0:
                        break
                    self._cond.wait(0.5 if left is None else min(left, 0.5))
                item = self._frames.popleft() if self._frames else None
            yield item

    def frames(self, idle_timeout_s: float | None = None) -> Iterator[Frame | None]:
        """Blocking iterator of frames (None on idle timeout; see :meth:`timed`)."""
        for item in self.timed(idle_timeout_s):
            yield None if item is None else item[1]

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()  # type: ignore[return-value]

    # ----- commands -----
    def send(self, text: str | bytes, timeout_s: float = 2.0) -> None:
        """Send a command line to the hat; LinkError if not connected."""
        self._call(self._ahat.send(text), timeout_s)

    def ask(self, text: str, timeout_s: float = 2.0) -> str:
        """Send a command and return the hat's reply text; LinkError on timeout."""
        return self._call(self._ahat.ask(text, timeout_s), timeout_s + 1.0)

    # ----- closing -----
    def close(self) -> None:
        """Close the link and stop its thread (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._call(self._ahat.aclose(), 10.0)
        finally:
            self._stop_loop()
            with self._cond:
                self._cond.notify_all()

    def __enter__(self) -> "Hat":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - best effort
        try:
            if not self._closed and self._loop.is_running():
                self.close()
        except Exception:
            pass
