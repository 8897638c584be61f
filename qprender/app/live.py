"""A live view of a running loop: the run's channels served over Foxglove's WebSocket
protocol (foxglove-sdk's server) on the loopback interface only.

The view has channels of its own (a [`RunChannels`][qprender.app.channels.RunChannels],
the log's topics and schemas), a listener of the controller beside the log: it publishes
the steps at `RATE` per second of device time (a screen shows no more; every step is in
the log), and every event. The server runs on the SDK's own threads. The control thread
only hands a message over: a client's messages wait in that client's queue of ``backlog``
messages, and when a slow client's queue is full its oldest message is dropped. A client
that connects, drops or stalls never reaches the loop; a server that cannot start is an
error before the first period (`LiveView` raises), never during the run.
"""

from __future__ import annotations

import foxglove

from ..errors import LiveViewError as LiveViewError  # defined in the one hierarchy, raised here
from ..kinematics import FingerChain
from .channels import RunChannels

#: Where the view listens: the loopback interface, never another address.
HOST = "127.0.0.1"
#: Foxglove's usual port.
DEFAULT_PORT = 8765
#: Messages queued per client before its oldest is dropped.
BACKLOG = 4096
#: The steps served per second of device time [Hz].
RATE = 100.0


class LiveView:
    """Serves a run live on ``ws://127.0.0.1:<port>``: add `channels` to the controller's
    listeners; they stop the server when the listeners stop.

    Args:
        chains: the device's fingers to draw (`Kinematics.chains()`).
        port: the TCP port (0: any free one; `port` says which).
        backlog: messages queued per client before its oldest is dropped.
        rate: the steps served per second of device time [Hz].

    Raises:
        LiveViewError: the port cannot be had (in use, or not allowed).
    """

    def __init__(self, chains: tuple[FingerChain, ...] = (), port: int = DEFAULT_PORT,
                 backlog: int = BACKLOG, rate: float = RATE) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port: must be 0-65535 (got {port})")
        #: the view's channels: a listener of the controller
        self.channels = channels = RunChannels(chains, step_rate=rate)
        try:
            self._server = foxglove.start_server(
                name="qprender", host=HOST, port=port, context=channels.context,
                message_backlog_size=backlog)
        except RuntimeError as exc:  # the SDK's error for a port it cannot bind
            raise LiveViewError(f"the live view cannot listen on {HOST}:{port}: "
                                f"{exc}") from None
        self.port = self._server.port
        self._stopped = False
        channels.stop_with(self.stop)

    @property
    def url(self) -> str:
        """Where Foxglove connects (Open connection → Foxglove WebSocket)."""
        return f"ws://{HOST}:{self.port}"

    def stop(self) -> None:
        """Stop serving (idempotent)."""
        if not self._stopped:
            self._stopped = True
            self._server.stop()
