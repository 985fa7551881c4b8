"""Subscriptions a worker thread waits on and takes itself, outside the node's executor.

Why: a message that an executor delivers to a worker thread crosses two or three threads
(rclpy's wait, its callback, the worker's condition variable), each a wait for the GIL: on
two cores that was milliseconds per hop, and sim_node's lockstep paid it for every sample
(docs/BENCHMARKS.md, sim_node). Here the worker blocks in ``rcl_wait`` on its own wait set
(the GIL released) and takes the messages as soon as they are in, on its own thread.

The subscriptions belong to the node (the graph shows them as the node's) but sit in a
callback group that no executor runs, so nothing else ever takes their messages. The wait
set is rclpy's own (``rclpy.wait_for_message`` uses the same one); it is not part of rclpy's
documented API, so :class:`WorkerInbox` is the only place that touches it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile

__all__ = ['NeverExecuted', 'WorkerInbox']


def _never_called(*_args: Any) -> None:
    """The executor never runs these entities; the worker takes their messages itself."""


class NeverExecuted(CallbackGroup):
    """A callback group no executor runs: it never adds its entities to its wait set."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        return None


class WorkerInbox:
    """Topics one worker thread waits for and takes (call :meth:`wait` from that thread only).

    ``add(msg_type, topic, qos, handler)`` before the first wait; ``handler(msg)`` runs on the
    worker's thread, in :meth:`wait`, for every message taken: the topics in the order they
    were added, each one's messages oldest first. :meth:`wake` (any thread) makes a
    :meth:`wait` return at once, or the next one if none is running.
    """

    def __init__(self, node: Node) -> None:
        self._node = node
        self._group = NeverExecuted()
        self._topics: list[tuple[Any, Any, Callable[[Any], None]]] = []
        self._wake = node.create_guard_condition(_never_called, callback_group=self._group)
        self._wait_set: Any = None
        self.taken = 0

    def add(self, msg_type: Any, topic: str, qos: QoSProfile,
            handler: Callable[[Any], None]) -> Any:
        """Subscribe ``topic`` for the worker; returns the rclpy Subscription."""
        if self._wait_set is not None:
            raise RuntimeError('WorkerInbox.add after the first wait')
        subscription = self._node.create_subscription(msg_type, topic, _never_called, qos,
                                                      callback_group=self._group)
        self._topics.append((msg_type, subscription, handler))
        return subscription

    def wake(self) -> None:
        """Make the worker's wait return (from any thread)."""
        self._wake.trigger()

    def wait(self, timeout_s: float) -> int:
        """Wait up to ``timeout_s`` for a message or a wake, then take and hand over every
        message already in; returns how many were taken."""
        if self._wait_set is None:
            self._wait_set = _rclpy.WaitSet(len(self._topics), 1, 0, 0, 0, 0,
                                            self._node.context.handle)
        wait_set = self._wait_set
        wait_set.clear_entities()
        for _msg_type, subscription, _handler in self._topics:
            wait_set.add_subscription(subscription.handle)
        wait_set.add_guard_condition(self._wake.handle)
        wait_set.wait(max(0, int(timeout_s * 1e9)))
        return self.take_all()

    def take_all(self) -> int:
        """Take every message already in (no waiting); returns how many."""
        taken = 0
        for msg_type, subscription, handler in self._topics:
            handle = subscription.handle
            while True:
                with handle:
                    got = handle.take_message(msg_type, False)
                if got is None:
                    break
                taken += 1
                handler(got[0])
        self.taken += taken
        return taken
