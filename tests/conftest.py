"""Session set-up shared by every test: DDS kept on this machine, one domain per session.

Fixtures live in ``tests/fixtures/``; this file only loads them and fixes the environment
before anything imports rclpy.
"""

import inspect
import os
import re

# Set before rclpy is imported anywhere: Fast DDS reads these at participant creation.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'SGI_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['SGI_TEST_DOMAIN_ID']
else:
    # One domain per pytest session, so concurrent sessions on this machine never meet.
    os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 200)
os.environ.setdefault('MPLBACKEND', 'Agg')

pytest_plugins = [
    'fixtures.devices',
    'fixtures.lab_graph',
    'fixtures.processes',
    'fixtures.ros',
    'fixtures.wall_clock',
]


# Fixtures that start ROS nodes or processes (in this process or as children): a test that
# uses one is a graph test, whatever it is marked.
GRAPH_FIXTURES = frozenset({
    'launcher', 'ros_node', 'lab_graph', 'emulator_process', 'bridge_rig', 'analysis_bags'})
# A test function that starts a child process or an rclpy context itself is a graph test too
# (a helper that does it for the test is not seen: mark such a test ``graph`` explicitly).
STARTS_PROCESS_OR_NODE = re.compile(
    r'\bsubprocess\.(?:run|Popen|call|check_call|check_output)\b|\bSupervised\.start\b'
    r'|\brclpy\.(?:init|create_node)\b')


def _starts_process_or_node(item) -> bool:
    function = getattr(item, 'function', None)
    if function is None:
        return False
    try:
        source = inspect.getsource(function)
    except (OSError, TypeError):  # no source (built or generated): judged by markers only
        return False
    return STARTS_PROCESS_OR_NODE.search(source) is not None


def pytest_configure(config) -> None:
    # The markers are declared in pyproject.toml; this guards a run that does not read it.
    for line in ('unit: no ROS node and no child process; the whole set runs in about a minute',
                 'graph: starts ROS nodes or processes (real rclpy, real executables)',
                 'ros: starts real rclpy nodes (in this process or as separate processes)',
                 'slow: more than about 2 s of CPU on an idle machine, or a long wait'):
        config.addinivalue_line('markers', line)


def pytest_collection_modifyitems(config, items) -> None:
    """Classify every test as ``unit`` or ``graph`` so ``-m unit`` / ``-m graph`` select them.

    A test is ``graph`` when it is marked ``graph`` or ``ros``, uses a fixture of
    :data:`GRAPH_FIXTURES` or starts a process or an rclpy context in its own body; ``unit``
    when it is neither graph nor ``slow``. An explicit
    ``unit`` marker on a test that is graph or slow is a collection error, so the explicit
    markers cannot drift from what the tests do.
    """
    import pytest

    wrong = []
    for item in items:
        names = {mark.name for mark in item.iter_markers()}
        fixtures = GRAPH_FIXTURES.intersection(getattr(item, 'fixturenames', ()))
        starts = _starts_process_or_node(item)
        graph = bool({'graph', 'ros'} & names or fixtures or starts)
        if 'unit' in names and (graph or 'slow' in names):
            why = (sorted(fixtures) or sorted({'graph', 'ros', 'slow'} & names)
                   or ['starts a process or an rclpy context'])
            wrong.append(f'{item.nodeid}: marked unit but {", ".join(why)}')
        if graph and 'graph' not in names:
            item.add_marker(pytest.mark.graph)
        if not graph and 'slow' not in names and 'unit' not in names:
            item.add_marker(pytest.mark.unit)
    if wrong:
        raise pytest.UsageError('explicit markers contradict the tests:\n  ' + '\n  '.join(wrong))
    _scale_test_timeouts(config, items)


def _scale_test_timeouts(config, items) -> None:
    """pytest-timeout's per-test limit follows ``SGI_TEST_TIMEOUT_SCALE`` like every deadline."""
    from fixtures.timeouts import timeout_scale
    import pytest

    scale = timeout_scale()
    if scale == 1:
        return
    default = config.getoption('timeout', None)
    for item in items:
        marker = item.get_closest_marker('timeout')
        kwargs = dict(marker.kwargs) if marker else {}
        base = (marker.args[0] if marker and marker.args else kwargs.pop('timeout', default))
        if base:
            item.add_marker(pytest.mark.timeout(float(base) * scale, **kwargs), append=False)
