"""Subscriptions that take every message already queued in one callback.

rclpy's executors hand a subscription ONE message per wait, and every wait rebuilds the wait
set in Python: about 0.3 ms of CPU per message on the lab PC class of machine, so a node
that listens to the 500 Hz IMU spends a third of a core on the executor alone, and a graph
of five such nodes on two cores falls behind (the recorder first: its bag then misses the end
of the trial). The bridge publishes each HTTP poll's samples as a burst, so when the executor
hands over the first message of a burst, the rest are already queued: taking them in the same
callback costs a quarter to a third as much per message (``bench/bench_draining.py``).

Messages are delivered in order, to the same callback, with the same arguments as a plain
subscription; at most ``max_batch`` extra messages per callback, so that a flood on one
topic cannot starve the node's other callbacks.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription

__all__ = ['DRAIN_MAX_BATCH', 'create_draining_subscription']

DRAIN_MAX_BATCH = 256  # extra messages taken per callback (0.5 s of IMU at 500 Hz)


def create_draining_subscription(node: Node, msg_type: Any, topic: str,
                                 callback: Callable[..., None], qos: QoSProfile, *,
                                 raw: bool = False, with_info: bool = False,
                                 max_batch: int = DRAIN_MAX_BATCH,
                                 **subscription_options: Any) -> Subscription:
    """``node.create_subscription`` whose callback also takes what is already queued.

    ``callback(msg)``, or ``callback(msg, info)`` with ``with_info`` (``info``: rclpy's
    message-info dict, times in ns), is called once per message, oldest first.
    ``subscription_options`` go to ``create_subscription`` (e.g. ``callback_group``).
    """
    if isinstance(max_batch, bool) or not isinstance(max_batch, int) or max_batch < 0:
        raise ValueError(f'max_batch must be an integer >= 0, got {max_batch!r}')
    holder: list[Subscription] = []

    def deliver(msg: Any, info: Any) -> None:
        if with_info:
            callback(msg, info)
        else:
            callback(msg)

    def on_message(msg: Any, info: Any) -> None:
        deliver(msg, info)
        handle = holder[0].handle
        for _ in range(max_batch):
            with handle:
                taken = handle.take_message(msg_type, raw)
            if taken is None:
                return
            deliver(*taken)

    subscription = node.create_subscription(msg_type, topic, on_message, qos, raw=raw,
                                            **subscription_options)
    holder.append(subscription)
    return subscription
