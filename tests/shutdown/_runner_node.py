"""A minimal node run by ``run_node`` (started as a process by test_node_runner.py).

Usage: ``python _runner_node.py {single,multi,winding,slowstart} [--ros-args -p ...]``.
``winding`` handles the first stop signal itself and ends by itself one tick later, with
exit code 7, so the hooks of run_node are all exercised. ``slowstart`` prints its ready line
and then goes on building itself for 1 s (as a node whose constructor asks a board).
"""

from __future__ import annotations

import sys
import threading

from rclpy.node import Node
from sgi_common.params import ParamSpec
from sgi_common.ros.node_runner import run_node
from sgi_common.ros.parameters import declare
from std_msgs.msg import String

SPECS = (ParamSpec('period_s', 0.05, 'Period of the tick', 's', 0.01, 1.0),
         ParamSpec('label', 'runner', 'Printed in every line'))


class RunnerNode(Node):
    def __init__(self, winding: bool, slow_start: bool = False) -> None:
        super().__init__('runner_node')
        values = declare(self, SPECS)
        self._label = values['label']
        self._winding = winding
        self._stopping = False
        self._done = False
        self._pub = self.create_publisher(String, 'runner/tick', 10)
        self.create_timer(values['period_s'], self._tick)
        print(f'{self._label} ready', flush=True)
        if slow_start:
            threading.Event().wait(1.0)  # still in the constructor when the signal comes

    def _tick(self) -> None:
        self._pub.publish(String(data='tick'))
        if self._stopping:
            self._done = True

    def on_stop_signal(self, signum: int) -> bool:
        if not self._winding:
            return False
        print(f'{self._label} winding down after signal {signum}', flush=True)
        self._stopping = True
        return True

    def is_done(self) -> bool:
        return self._done

    def exit_code(self) -> int:
        return 7 if self._done else 0

    def before_shutdown(self, executor: object) -> None:
        print(f'{self._label} before_shutdown with {type(executor).__name__}', flush=True)


def main() -> int:
    kind = sys.argv[1]
    return run_node(lambda: RunnerNode(kind == 'winding', kind == 'slowstart'), args=sys.argv,
                    name='runner_node', threads=3 if kind == 'multi' else 1)


if __name__ == '__main__':
    sys.exit(main())
