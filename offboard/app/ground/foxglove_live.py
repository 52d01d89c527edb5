"""Live Foxglove: the ground station's telemetry over the Foxglove WebSocket protocol
(``foxglove.websocket.v1``, served by the foxglove-sdk), the very messages and schemas of the MCAP
recording (:mod:`offboard.app.ground.fox_messages`), so one Foxglove layout opens both.

::

    live = FoxgloveLive(8765).start()      # ws://127.0.0.1:8765
    station.add_listener(live.on_message)
    ...
    live.close()

Channels are advertised as vehicles appear (one per vehicle and topic). A slow client loses the
oldest data messages (the SDK's per-client backlog), never slows the station.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from offboard.app.ground.fox_messages import SCHEMAS, FoxBuilder, FoxMessage
from offboard.io.telemetry import Message


class FoxgloveLive:
    def __init__(
        self,
        port: int = 8765,
        host: str = "127.0.0.1",
        builder: FoxBuilder | None = None,
        name: str = "offboard ground",
    ) -> None:
        self.port = port
        self.host = host
        self.name = name
        self.builder = FoxBuilder() if builder is None else builder
        self.sent = 0
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._ctx: Any = None
        self._server: Any = None

    def start(self) -> FoxgloveLive:
        import foxglove

        self._ctx = foxglove.Context()
        self._server = foxglove.start_server(
            name=self.name, host=self.host, port=self.port, context=self._ctx
        )
        self.port = int(self._server.port)
        return self

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, fm: FoxMessage) -> Any:
        ch = self._channels.get(fm.topic)
        if ch is None:
            # a new vehicle: advertise all its topics at once, so that a client subscribed now
            # gets its first event or scene too (the SDK keeps no history)
            for name in SCHEMAS:
                self._open(FoxMessage(fm.vehicle_id, name, b"", 0, 0))
            ch = self._channels[fm.topic]
        return ch

    def _open(self, fm: FoxMessage) -> None:
        import foxglove

        if fm.topic in self._channels:
            return
        sch = fm.schema
        self._channels[fm.topic] = foxglove.Channel(
            fm.topic,
            schema=foxglove.Schema(name=sch.name, encoding="jsonschema", data=sch.data),
            message_encoding="json",
            context=self._ctx,
            metadata={"vehicle_id": fm.vehicle_id, "stream": fm.name},
        )

    def on_message(self, msg: Message) -> None:
        """A ground-station listener: one telemetry message -> its Foxglove messages."""
        now_ns = time.time_ns()
        with self._lock:
            if self._server is None:
                return
            for fm in self.builder.messages(msg, now_ns):
                self._channel(fm).log(fm.data, log_time=now_ns)
                self.sent += 1

    def close(self) -> None:
        with self._lock:
            server, self._server = self._server, None
            channels, self._channels = self._channels, {}
        for ch in channels.values():
            ch.close()
        if server is not None:
            server.stop()


def serve_station(station: Any, port: int | None, host: str = "127.0.0.1") -> FoxgloveLive | None:
    """``offboard ground --foxglove PORT``: serve ``station``'s telemetry (None: no port given)."""
    import sys

    if port is None:
        return None
    live = FoxgloveLive(port, host).start()
    station.add_listener(live.on_message)
    print(f"foxglove: {live.url} (open it in Foxglove: Open connection)", file=sys.stderr,
          flush=True)
    return live
