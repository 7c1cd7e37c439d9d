"""The connected clients of a bridge or endpoint, by id: the bookkeeping both front ends share.

Ids count from 1 per registry; ``add`` and ``remove`` return how many clients are connected after the
change, read under the owner's lock, so a log line or a /client_count update states a consistent number.
"""
import itertools


class ClientRegistry:
    """``by_id``: id -> client (any object with ``id`` and ``close()``); ``lock``: the owner's lock."""

    def __init__(self, lock):
        self.lock = lock
        self.by_id = {}
        self._ids = itertools.count(1)

    def new_id(self) -> int:
        return next(self._ids)

    def add(self, client) -> int:
        with self.lock:
            self.by_id[client.id] = client
            return len(self.by_id)

    def remove(self, client) -> int:
        """Close the client (what it holds is released) and forget it; safe to call twice."""
        client.close()
        with self.lock:
            self.by_id.pop(client.id, None)
            return len(self.by_id)

    def count(self) -> int:
        with self.lock:
            return len(self.by_id)


def begin_close(client) -> bool:
    """The first step of closing a client, shared by both front ends: mark it closed (under its lock), drop
    its queued slow work and stop its outbox. False if it was closed already (close is then a no-op)."""
    with client.lock:
        if client.closed:
            return False
        client.closed = True
        client._serial.clear()
    client.outbox.shutdown()
    return True
