"""A zenoh subscriber for code slower than the samples: it keeps up, or it learns exactly what it missed.

zenoh calls a subscriber's callback on its own network thread. A callback that works (50 ms
a sample at 200 Hz) holds that thread: the session stops reading its link, the bridge's
queue for it fills and drops (congestion control DROP), the lease runs out and the peer is
dropped, and the session's own gets time out, since their replies wait behind the same thread.
`Follower`'s callback only queues (a bounded drop-oldest queue, `bridge.telemetry.publisher.
DropOldestQueue`), so zenoh's thread never waits and gets keep working; the slow code `take`s
samples when it can; sequence numbers (`KeyTally`, as msv-log counts them) show each gap; the
vessels' final manifests (`<p>/<id>/manifest`, put once at the bridge's exit) are kept apart from
the queue, never dropped, and tell the tail. `missed()` then says, per key, how many samples it
never took and why: `head` (before the first taken), `gaps`, `tail` (after the last taken).
docs/telemetry.md, "Knowing what you missed".
"""
from __future__ import annotations

import json
import threading

import zenoh

from bridge.telemetry.logger import KeyTally
from bridge.telemetry.publisher import DropOldestQueue


class Follower:
    def __init__(self, session: zenoh.Session, key: str = "msv/**", capacity: int = 1024):
        self.queue = DropOldestQueue(capacity)
        self.tally: dict[str, KeyTally] = {}
        self.manifests: dict[str, dict] = {}
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._arrived)

    def _arrived(self, s: zenoh.Sample) -> None:  # zenoh's thread: queue and return
        key, payload = str(s.key_expr), s.payload.to_bytes()
        if key.endswith("/manifest"):
            with self._lock:
                self.manifests[key] = json.loads(payload)
            return
        self.queue.put((key, payload))

    def take(self, timeout: float) -> list[tuple[str, dict]]:
        """The samples queued (waiting at most `timeout` for the first), decoded, each counted."""
        out = []
        for key, payload in self.queue.take_all(timeout):
            try:
                sample = json.loads(payload)
            except ValueError:
                continue
            seq = sample.get("seq") if isinstance(sample, dict) else None
            self.tally.setdefault(key, KeyTally()).add(seq if isinstance(seq, int) else None)
            out.append((key, sample))
        return out

    def missed(self) -> dict[str, dict]:
        """Per key of a final manifest received: samples `published`, `taken`, and those never taken
        as `head` + `gaps` + `tail` (`complete`: the manifest was final, so the tail is known)."""
        with self._lock:
            manifests = list(self.manifests.values())
        out = {}
        for manifest in manifests:
            for key, k in manifest.get("keys", {}).items():
                t = self.tally.get(key, KeyTally())
                last = t.last_seq if t.last_seq is not None else -1
                out[key] = {"published": k["published"], "taken": t.samples, "head": t.first_seq or 0,
                            "gaps": t.gaps, "tail": k["last_seq"] - last, "complete": bool(manifest.get("final"))}
        return out

    def close(self) -> None:
        self.sub.undeclare()
