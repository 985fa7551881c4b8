"""create_draining_subscription with real rclpy: every message of a burst arrives, in order,
with its info, and one callback takes at most ``max_batch`` extra messages."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros

BURST = 300


def _burst(max_batch: int, with_info: bool) -> tuple[list, list[int]]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sgi_common.ros.draining import create_draining_subscription
    from std_msgs.msg import UInt32

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        publisher_node = rclpy.create_node('drain_pub', context=context)
        subscriber_node = rclpy.create_node('drain_sub', context=context)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        received: list = []
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(subscriber_node)
        calls: list[int] = []

        def on_message(*args) -> None:
            received.append(args)

        subscription = create_draining_subscription(
            subscriber_node, UInt32, 'drain_test', on_message, qos, with_info=with_info,
            max_batch=max_batch)
        # Count the executor's callbacks: each is one taken message plus its drained batch.
        inner = subscription.callback

        def counting(msg, info) -> None:
            before = len(received)
            inner(msg, info)
            calls.append(len(received) - before)

        subscription.callback = counting
        publisher = publisher_node.create_publisher(UInt32, 'drain_test', qos)
        for _ in range(200):
            if publisher.get_subscription_count() and subscription.get_publisher_count():
                break
            executor.spin_once(timeout_sec=0.05)
        for value in range(BURST):
            publisher.publish(UInt32(data=value))
        for _ in range(5000):
            if len(received) >= BURST:
                break
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        return received, calls
    finally:
        rclpy.try_shutdown(context=context)


def test_a_burst_arrives_whole_in_order_in_few_callbacks():
    received, calls = _burst(max_batch=256, with_info=False)
    assert [args[0].data for args in received] == list(range(BURST))
    assert all(len(args) == 1 for args in received)
    # Far fewer executor callbacks than messages, none taking more than 1 + max_batch.
    assert len(calls) < BURST / 4
    assert max(calls) <= 257


def test_info_is_passed_and_max_batch_bounds_one_callback():
    received, calls = _burst(max_batch=10, with_info=True)
    assert [args[0].data for args in received] == list(range(BURST))
    assert all('source_timestamp' in args[1] for args in received)
    assert max(calls) <= 11
    assert len(calls) >= BURST // 11


def test_max_batch_must_be_a_whole_number():
    from sgi_common.ros.draining import create_draining_subscription

    with pytest.raises(ValueError, match='max_batch'):
        create_draining_subscription(None, object, 't', print, None, max_batch=-1)
