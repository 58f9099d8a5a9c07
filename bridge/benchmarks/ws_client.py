"""A Foxglove WebSocket client written from the protocol's spec, as an outsider would: the
`websockets` package, subprotocol `foxglove.sdk.v1` (foxglove-sdk 0.30 refuses the older
name `foxglove.websocket.v1` alone; the messages are the same), serverInfo and advertise as JSON text frames,
subscribe by channel id, message data as binary frames (opcode 1, subscription id u32,
log time u64, payload), the server's time (opcode 2, u64), and a playback control request
(client binary opcode 3). It collects on a thread so a test waits on events; each message's
receive time is `time.perf_counter_ns()` (CLOCK_MONOTONIC, shared by the processes of one
machine), for latency. It imports nothing of the project: tests and benchmarks use it as
an outsider's client."""
from __future__ import annotations

import asyncio
import json
import struct
import threading
import time

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


class FoxgloveClient:
    def __init__(self, url: str, topics: set[str] | None = None, delay_s: float = 0.0):
        self.url = url
        self.delay_s = delay_s  # > 0: a slow client, that long on each message (its reading stalls meanwhile)
        self.topics = topics  # None: subscribe to every channel advertised
        self.server_info: dict | None = None
        self.channels: dict[int, dict] = {}  # channel id -> its advertisement
        self.subscribed: dict[int, int] = {}  # subscription id -> channel id
        self.messages: list[tuple[str, int, bytes, int]] = []  # (topic, log time ns, payload, receive ns)
        self.server_times: list[int] = []
        self.other_binary: list[bytes] = []
        self.changed = threading.Condition()
        self._outbox: asyncio.Queue | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None  # why the connection ended early, if it did
        self._thread = threading.Thread(target=self._main, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        try:
            asyncio.run(self._run())
        except Exception as exc:  # a test or benchmark reads it
            self.error = exc

    async def _run(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._outbox = asyncio.Queue()
        async with websockets.connect(self.url, subprotocols=SUBPROTOCOLS, max_size=None) as ws:
            self.subprotocol = ws.subprotocol
            sender = asyncio.create_task(self._send(ws))
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except asyncio.TimeoutError:
                    continue
                except websockets.ConnectionClosed as exc:
                    self.error = exc
                    break
                if isinstance(frame, str):
                    await self._text(ws, json.loads(frame))
                else:
                    self._binary(frame)
            sender.cancel()

    async def _send(self, ws) -> None:
        while True:
            await ws.send(await self._outbox.get())

    async def _text(self, ws, msg: dict) -> None:
        with self.changed:
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                new = []
                for ch in msg["channels"]:
                    self.channels[ch["id"]] = ch
                    if self.topics is None or ch["topic"] in self.topics:
                        sub = len(self.subscribed) + 1
                        self.subscribed[sub] = ch["id"]
                        new.append({"id": sub, "channelId": ch["id"]})
                if new:
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            self.changed.notify_all()

    def _binary(self, frame: bytes) -> None:
        if self.delay_s and frame[0] == 1:
            time.sleep(self.delay_s)
        now = time.perf_counter_ns()
        with self.changed:
            if frame[0] == 1:
                sub, t = struct.unpack_from("<IQ", frame, 1)
                self.messages.append((self.channels[self.subscribed[sub]]["topic"], t, frame[13:], now))
            elif frame[0] == 2:
                self.server_times.append(struct.unpack_from("<Q", frame, 1)[0])
            else:
                self.other_binary.append(frame)
            self.changed.notify_all()

    def playback(self, play: bool, speed: float = 1.0, seek_ns: int | None = None, request_id: str = "r") -> None:
        rid = request_id.encode()
        frame = struct.pack("<BBfBQI", 3, 0 if play else 1, speed, seek_ns is not None, seek_ns or 0, len(rid)) + rid
        self._loop.call_soon_threadsafe(self._outbox.put_nowait, frame)

    def wait(self, predicate, timeout: float = 30.0) -> bool:
        with self.changed:
            return self.changed.wait_for(lambda: predicate(self), timeout)

    def of(self, topic: str) -> list[tuple[int, bytes]]:
        with self.changed:
            return [(t, p) for top, t, p, _ in self.messages if top == topic]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
