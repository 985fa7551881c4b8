"""``run_node()``: the ``main()`` of every SGI node.

What it does, in order:

1. ``rclpy.init`` WITHOUT rclpy's signal handlers, and its own SIGINT/SIGTERM handlers that
   only set a stop flag. rclpy's handler shuts the context down at once, under a spinning
   (multi-threaded) executor: the wait set became invalid, rclpy raised RCLError and the
   node exited 1, and a node could not switch its pump off on the way out.
2. Builds the node with ``factory()``. A bad start-up parameter
   (:class:`~sgi_common.params.ParamValueError`, a token that cannot be read
   (:class:`~sgi_common.secrets.SecretError`), rclpy's parameter exceptions, or the
   caller's ``config_errors``) ends the process with exit code 2 and ONE line on stderr,
   ``<name>: refusing to start: <reason>``, no traceback.
3. Spins with ``spin_once`` in a loop that looks at the stop flag at least every
   :data:`SPIN_PERIOD_S`, on a single-threaded executor (``threads=1``) or a
   MultiThreadedExecutor. ``spin_once`` is called WITHOUT a timeout: with one, rclpy builds
   and destroys a timeout timer for every wait, about a fifth more CPU per message, which a
   recorder at 1 kHz on a loaded machine cannot afford. Instead a small thread triggers a
   guard condition of the node every :data:`SPIN_PERIOD_S`, so that ``spin_once`` returns,
   Python runs the pending signal handler and the loop sees the stop flag.
4. On the way out, with the context still up: the node's ``before_shutdown(executor)``
   (e.g. pump off, acknowledged), then ``destroy_node``, executor shutdown and
   ``rclpy.try_shutdown`` - always, in ``finally``.

Optional hooks, looked up on the node (duck typing):

- ``before_shutdown(executor) -> None``: the last words, the executor still usable.
- ``on_stop_signal(signum) -> bool``: the first SIGINT/SIGTERM; return True if the node
  winds down by itself (then the loop goes on until ``is_done()``); a second signal stops
  the loop at once (exit code 130).
- ``is_done() -> bool``: the loop ends when it returns True.
- ``exit_code() -> int``: the process exit code after the loop ended (default 0).

A stop signal that arrives while ``factory()`` runs is handled as soon as the node exists
(a second one leaves the constructor at once).

Exit codes: 0 normal end or one stop signal; 2 refused configuration; 130 two signals
before the node was up, or a second signal while it was winding down; else the node's
``exit_code()``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import signal
import sys
import threading
from typing import Any

import rclpy
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from sgi_common.params import ParamValueError
from sgi_common.secrets import SecretError

__all__ = ['EXIT_CONFIG', 'EXIT_INTERRUPTED', 'SPIN_PERIOD_S', 'run_node']

SPIN_PERIOD_S = 0.1
EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130
CONFIG_ERRORS: tuple[type[BaseException], ...] = (
    ParamValueError, SecretError, InvalidParameterValueException,
    InvalidParameterTypeException, ParameterException)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _one_line(error: BaseException) -> str:
    return ' '.join(str(error).split()) or type(error).__name__


def _exit_code(node: Node | None) -> int:
    exit_code = getattr(node, 'exit_code', None)
    return int(exit_code()) if exit_code is not None else 0


def _no_op() -> None:
    """The waker's guard-condition callback: its only job is to make spin_once return."""


def _wake_periodically(waker: Any, stop: threading.Event) -> None:
    while not stop.wait(SPIN_PERIOD_S):
        waker.trigger()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None, *,
             name: str | None = None, threads: int = 1,
             config_errors: tuple[type[BaseException], ...] = (),
             executor_shutdown_timeout_s: float = 2.0) -> int:
    """Run the node ``factory()`` builds until a stop signal; return the exit code.

    ``args``: the command line for rclpy (None: ``sys.argv``). ``name``: the program name of
    the refusal line (default: the executable). ``threads``: 1 for a SingleThreadedExecutor,
    more for a MultiThreadedExecutor with that many threads. ``config_errors``: further
    exception types that mean "refused configuration" while the node is built.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f'threads must be an integer >= 1, got {threads!r}')
    program = name or (sys.argv[0].rsplit('/', 1)[-1] if sys.argv and sys.argv[0] else 'node')
    rclpy.init(args=None if args is None else list(args),
               signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    state: dict[str, Any] = {'node': None, 'signals': 0, 'pending': None, 'winding': False,
                            'forced': False}

    def on_signal(signum: int, _frame: object) -> None:
        state['signals'] += 1
        node = state['node']
        if node is None:
            if state['pending'] is not None:
                raise KeyboardInterrupt  # a second one while the node is built: leave now
            # The node is still being built (its ready line may already be out): handle the
            # signal as soon as it exists.
            state['pending'] = signum
            return
        handle_stop(node, signum)

    def handle_stop(node: Node, signum: int) -> None:
        if state['winding']:
            state['forced'] = True  # a second signal while the node winds down: leave now
        else:
            handler = getattr(node, 'on_stop_signal', None)
            if handler is not None and handler(signum):
                state['winding'] = True
                return  # the node winds down by itself and says so through is_done()
        stop.set()

    previous = {signum: signal.signal(signum, on_signal) for signum in STOP_SIGNALS}
    executor: Executor = (SingleThreadedExecutor() if threads == 1
                          else MultiThreadedExecutor(num_threads=threads))
    node: Node | None = None
    waker_stop = threading.Event()
    waker_thread: threading.Thread | None = None
    code = 0
    try:
        try:
            node = factory()
        except (*CONFIG_ERRORS, *config_errors) as error:
            print(f'{program}: refusing to start: {_one_line(error)}', file=sys.stderr,
                  flush=True)
            return EXIT_CONFIG
        state['node'] = node
        if state['pending'] is not None:
            handle_stop(node, state['pending'])
        executor.add_node(node)
        is_done = getattr(node, 'is_done', None)
        waker = node.create_guard_condition(_no_op)
        waker_thread = threading.Thread(target=_wake_periodically, args=(waker, waker_stop),
                                        name='run_node waker', daemon=True)
        waker_thread.start()
        # spin_once returns after each callback (or hand-off), at the latest when the waker
        # fires (every SPIN_PERIOD_S).
        while not stop.is_set() and rclpy.ok():
            if is_done is not None and is_done():
                break
            executor.spin_once()
        code = EXIT_INTERRUPTED if state['forced'] else _exit_code(node)
    except ExternalShutdownException:
        # Something shut the context down (e.g. a failed worker): the node says how it ended.
        code = _exit_code(node)
    except KeyboardInterrupt:
        code = EXIT_INTERRUPTED
    finally:
        waker_stop.set()
        if waker_thread is not None:
            waker_thread.join()
        if node is not None:
            hook = getattr(node, 'before_shutdown', None)
            if hook is not None and rclpy.ok():
                hook(executor)
        executor.shutdown(timeout_sec=executor_shutdown_timeout_s)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    return code
