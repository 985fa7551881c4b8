"""The QoS profile of each :class:`~sgi_common.topics.QosKind`: built here and nowhere else."""

from __future__ import annotations

from typing import Any

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from sgi_common.topics import (
    COMMAND_DEPTH,
    HANDSHAKE_DEPTH,
    LATCHED_DEPTH,
    STREAM_DEPTH,
    QosKind,
    Topic,
)

__all__ = ['QosKind', 'QuietEvents', 'profile', 'quiet_publisher_events',
           'quiet_subscription_events', 'topic_profile']

_PROFILES: dict[QosKind, tuple[int, ReliabilityPolicy, DurabilityPolicy]] = {
    QosKind.STREAM: (STREAM_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    QosKind.LATCHED: (LATCHED_DEPTH, ReliabilityPolicy.RELIABLE,
                      DurabilityPolicy.TRANSIENT_LOCAL),
    QosKind.COMMAND: (COMMAND_DEPTH, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    QosKind.HANDSHAKE: (HANDSHAKE_DEPTH, ReliabilityPolicy.RELIABLE,
                        DurabilityPolicy.VOLATILE),
    QosKind.LIVENESS: (COMMAND_DEPTH, ReliabilityPolicy.BEST_EFFORT,
                       DurabilityPolicy.VOLATILE),
}


def profile(kind: QosKind, depth: int | None = None) -> QoSProfile:
    """A new QoSProfile of ``kind`` (keep-last).

    ``depth`` overrides the kind's history depth, for a subscriber that must buffer more than
    the publisher keeps (e.g. a consumer that may stall while a 1 kHz backlog arrives); the
    reliability and durability, which decide whether endpoints match, never change.
    """
    if not isinstance(kind, QosKind):
        raise TypeError(f'QoS kind must be a QosKind, got {kind!r}')
    default_depth, reliability, durability = _PROFILES[kind]
    if depth is not None and (isinstance(depth, bool) or not isinstance(depth, int)
                              or depth < 1):
        raise ValueError(f'QoS depth must be an integer >= 1, got {depth!r}')
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=default_depth if depth is None else depth,
                      reliability=reliability, durability=durability)


def topic_profile(topic: Topic, depth: int | None = None) -> QoSProfile:
    """:func:`profile` of ``topic``'s kind."""
    return profile(topic.qos, depth)


# rclpy gives every publisher and subscription two default QoS event handlers (incompatible
# QoS, incompatible type) that only log; each is a waitable the executor adds to its wait set
# and polls on EVERY wait, in Python. A node on the per-sample path (the controller at 500 Hz
# in a lockstep simulation) spent a large part of each sample there. Every topic's QoS
# comes from this module, so the project's own nodes cannot disagree; a foreign tool that
# asks for an incompatible QoS still gets the warning from its own handlers.


def quiet_publisher_events() -> PublisherEventCallbacks:
    """Event callbacks for ``create_publisher``: none (no waitables for the executor)."""
    return PublisherEventCallbacks(use_default_callbacks=False)


def quiet_subscription_events() -> SubscriptionEventCallbacks:
    """Event callbacks for ``create_subscription``: none (no waitables for the executor)."""
    return SubscriptionEventCallbacks(use_default_callbacks=False)


class QuietEvents:
    """Node mixin (``class MyNode(QuietEvents, Node)``): its publishers and subscriptions,
    rclpy's own ones made in ``Node.__init__`` (parameter events, the /clock of sim time)
    included, get no default QoS event handlers unless the caller passes some."""

    def create_publisher(self, *args: Any, event_callbacks: Any = None, **kwargs: Any) -> Any:
        return super().create_publisher(  # type: ignore[misc]
            *args, event_callbacks=event_callbacks or quiet_publisher_events(), **kwargs)

    def create_subscription(self, *args: Any, event_callbacks: Any = None,
                            **kwargs: Any) -> Any:
        return super().create_subscription(  # type: ignore[misc]
            *args, event_callbacks=event_callbacks or quiet_subscription_events(), **kwargs)
