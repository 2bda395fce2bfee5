"""A run's log served live over the Foxglove WebSocket protocol, and a recorded log replayed.

`LiveServer` is Foxglove's own server (the ``foxglove-sdk`` package, the ``live`` extra) with
the log's topics as its channels: the recorder hands it every message it writes to
``run.mcap``, byte for byte, with the same schema and topic, so that Foxglove (or
Lichtblick) opens the live connection with the layout made for the file. The server also
broadcasts the log's clock (the simulated time), so the client's timeline is the run's.

What a client does never reaches the run: the server sends from its own threads and keeps
at most ``message_backlog_size`` messages per client, dropping the oldest for a client that
reads too slowly (and disconnecting one that stops reading control messages altogether);
publishing into it never waits. With no client subscribed to a topic, a message costs one
check (`foxglove.Channel.has_sinks`).

`replay` streams a recorded ``run.mcap`` (finished, or cut short by a kill) to such a server
at a chosen multiple of its recorded pace.
"""

from __future__ import annotations

import math
import re
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from rover_sim.errors import UserError

if TYPE_CHECKING:
    from rover_sim.records.report import LogMessage

__all__ = ["DEFAULT_HOST", "LiveAddress", "LiveServer", "replay"]

#: Nothing listens beyond this machine unless the address names another interface.
DEFAULT_HOST = "127.0.0.1"
#: Messages kept per client before the oldest is dropped (the SDK's default).
BACKLOG_MESSAGES = 1024
#: How long a server with subscribers stays up after its last message, seconds.
DRAIN_S = 1.0

_HOST = re.compile(r"^[A-Za-z0-9.\-]+$|^\[[0-9A-Fa-f:.]+\]$")


@dataclass(frozen=True)
class LiveAddress:
    """Where a live server listens: ``host`` (an interface's address or name) and ``port``
    (0: any free port, chosen when the server starts)."""

    host: str
    port: int

    @classmethod
    def parse(cls, text: str, *, option: str = "--live") -> LiveAddress:
        """``[HOST:]PORT`` (IPv6 hosts in brackets), the host 127.0.0.1 when left out.

        Raises:
            UserError: not of that form, or a port outside 0-65535.
        """
        text = str(text).strip()
        host, sep, port_text = text.rpartition(":")
        host = host if sep else DEFAULT_HOST
        if not port_text.isdigit() or not 0 <= int(port_text) <= 65535 or not _HOST.match(host):
            raise UserError(
                f"{option} takes [HOST:]PORT with PORT in 0-65535 (0: any free port), e.g. 8765 or "
                f"0.0.0.0:8765, got {text!r}"
            )
        return cls(host.strip("[]"), int(port_text))

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError as error:
        raise UserError(
            f"a live stream needs Foxglove's SDK: pip install 'rover-sim[live]' (foxglove-sdk) ({error})"
        ) from None
    return foxglove


class LiveServer:
    """A Foxglove WebSocket server for one run's topics (or a replay's).

    Args:
        address: where to listen (`LiveAddress`).
        name: the server's name, shown by the client.

    Attributes:
        address: the address it listens on, with the port it got (``port`` 0 asks for any).
        url: ``ws://HOST:PORT``, what a client connects to.

    Raises:
        UserError: the SDK is missing, or the address cannot be listened on (in use, not
            this machine's).
    """

    def __init__(self, address: LiveAddress, *, name: str = "rover-sim") -> None:
        foxglove = _foxglove()
        from foxglove.websocket import Capability

        self._foxglove = foxglove
        self._context = foxglove.Context()  # its own channels: no other server or log sees them
        try:
            self._server = foxglove.start_server(
                name=name,
                host=address.host,
                port=address.port,
                capabilities=[Capability.Time],
                context=self._context,
                message_backlog_size=BACKLOG_MESSAGES,
            )
        except Exception as error:  # the SDK raises its own error type for a bind failure
            raise UserError(f"cannot serve a live stream on {address}: {error}") from None
        self.address = LiveAddress(address.host, int(self._server.port))
        host = f"[{self.address.host}]" if ":" in self.address.host else self.address.host
        self.url = f"ws://{host}:{self.address.port}"
        self._channels: dict[str, Any] = {}
        self._schemas: dict[str, tuple[str, str, bytes]] = {}
        self._time_ns = -1
        self._closed = False

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema: bytes) -> None:
        """Advertise ``topic`` (JSON messages of the named schema); again for a known topic
        is a no-op, and a topic keeps its first schema."""
        if topic in self._channels:
            return
        foxglove = self._foxglove
        self._channels[topic] = foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=schema_name, encoding=schema_encoding, data=schema),
            message_encoding="json",
            context=self._context,
        )
        self._schemas[topic] = (schema_name, schema_encoding, schema)

    def publish(self, topic: str, time_ns: int, data: bytes) -> None:
        """Send one message (its JSON bytes) at log time ``time_ns`` to the clients
        subscribed to ``topic``, and advance the clock the server broadcasts."""
        if self._closed:
            return
        if time_ns > self._time_ns:
            self._time_ns = time_ns
            self._server.broadcast_time(time_ns)
        channel = self._channels[topic]
        if channel.has_sinks():
            channel.log(data, log_time=time_ns)

    def has_subscribers(self) -> bool:
        """Whether any client is subscribed to any of the channels."""
        return any(channel.has_sinks() for channel in self._channels.values())

    def restart_session(self) -> None:
        """Tell clients a new run begins on the same topics (its clock starts again)."""
        self._time_ns = -1
        self._server.clear_session()

    def close(self) -> None:
        """Stop listening; idempotent. With a client subscribed, the server first stays up
        `DRAIN_S` seconds so that the messages queued for it go out (the SDK sends from its
        own threads and has no flush; stopping drops what is queued)."""
        if self._closed:
            return
        self._closed = True
        if self.has_subscribers():
            time.sleep(DRAIN_S)
        for channel in self._channels.values():
            channel.close()
        self._server.stop()

    def __enter__(self) -> LiveServer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


# -- replay ----------------------------------------------------------------------------------


def _paced(
    messages: tuple[LogMessage, ...], speed: float, clock: Callable[[], float], sleep: Callable[[float], None]
) -> Iterator[LogMessage]:
    """``messages`` at ``speed`` times their log pace (``speed`` 0: as fast as possible)."""
    if not messages:
        return
    first_ns = messages[0].log_time_ns
    started = clock()
    for message in messages:
        if speed > 0:
            due = started + (message.log_time_ns - first_ns) / 1e9 / speed
            wait = due - clock()
            if wait > 0:
                sleep(wait)
        yield message


def replay(
    source: Path,
    address: LiveAddress,
    *,
    speed: float = 1.0,
    wait_for_client_s: float | None = None,
    out: IO[str] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> dict[str, Any]:
    """Stream the log at ``source`` (a run folder or its ``run.mcap``) to a live server.

    Args:
        speed: multiple of the recorded pace; 0 sends as fast as the server takes them.
        wait_for_client_s: wait up to this long for a client to subscribe before starting
            (None: start at once); the replay starts when one has subscribed, after half a
            second more for its other subscriptions.

    Returns:
        a summary: messages sent, the log's span in simulated seconds, whether the file was
        cut short (and where), the wall time taken.

    Raises:
        UserError: no such log, a file that is no MCAP log, or a bad ``speed``.
    """
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed >= 0):
        raise UserError(
            f"--speed takes a multiple of the recorded pace >= 0 (0: as fast as possible), got {speed!r}"
        )
    path = source / "run.mcap" if source.is_dir() else source
    if not path.is_file():
        raise UserError(
            f"{source}: no run log here (expected a run folder holding run.mcap, or a .mcap file)"
        )
    from rover_sim.records.report import read_log

    try:
        log = read_log(path)
    except OSError as exc:
        raise UserError(f"{path}: cannot read it: {exc.strerror or exc}") from None
    # Log-time order across topics (the sort is stable: each topic keeps its own order).
    messages, error = tuple(sorted(log.messages, key=lambda m: m.log_time_ns)), log.error
    if not messages:
        raise UserError(f"{path}: holds no messages to replay" + (f" ({error})" if error else ""))
    out = sys.stderr if out is None else out
    with LiveServer(address, name=f"rover-sim replay of {path.parent.name or path.name}") as server:
        for channel in log.channels:
            server.channel(channel.topic, channel.schema_name, channel.schema_encoding, channel.schema)
        pace = "full speed" if speed == 0 else f"{speed:g}x its recorded pace"
        print(f"rover-sim: replaying {path} live on {server.url} at {pace}", file=out)
        if wait_for_client_s is not None:
            _wait_for_subscriber(server, wait_for_client_s, clock, sleep, out)
        began = clock()
        for message in _paced(messages, float(speed), clock, sleep):
            server.publish(message.topic, message.log_time_ns, message.data)
        wall_s = clock() - began
    span_s = (messages[-1].log_time_ns - messages[0].log_time_ns) / 1e9
    note = f"; the log was cut short ({error}): replayed what it holds" if error else ""
    print(f"replayed {len(messages)} messages ({span_s:.1f} simulated s) in {wall_s:.1f} s{note}", file=out)
    return {"messages": len(messages), "span_s": span_s, "wall_s": wall_s, "cut_short": error}


def _wait_for_subscriber(
    server: LiveServer,
    limit_s: float,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    out: IO[str],
) -> None:
    print(f"waiting up to {limit_s:g} s for a client on {server.url} ...", file=out)
    deadline = clock() + limit_s
    while clock() < deadline:
        if server.has_subscribers():
            sleep(0.5)  # the client's other subscriptions follow its first
            return
        sleep(0.05)
    print("no client subscribed: replaying anyway", file=out)
