"""The service's event fan-out: a subscriber that falls behind starts again from a snapshot."""

from __future__ import annotations

from bench.service.manager import DROP, EventHub


def test_a_subscriber_that_falls_behind_gets_drop_instead_of_a_gap():
    hub = EventHub()
    slow, fresh = hub.subscribe(), hub.subscribe()
    for i in range(1000):
        hub.publish({"type": "progress", "i": i})
    fresh.queue.clear()  # a reader that keeps up
    hub.publish({"type": "state", "i": 1000})  # one too many for the slow one
    assert list(slow.queue) == [DROP]  # its stream ends; it reconnects from a snapshot
    assert list(fresh.queue) == [{"type": "state", "i": 1000}]
