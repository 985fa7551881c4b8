"""release_node's parameters: one table (ROS-free) of names, defaults, units and ranges.

``release_node`` declares :data:`PARAMETERS` with :func:`sgi_common.ros.parameters.declare`
(bad values refused with the reason, never clamped); ``config/release_node.yaml`` holds
exactly the defaults (a test compares them) and ``docs/interfaces/release_node.md`` shows
the table.
"""

from __future__ import annotations

from sgi_common.firmware.wire import board_url_problem
from sgi_common.params import ParamSpec, ParamValueError, by_name, check


def _node_names(names: list[str]) -> str | None:
    bad = [n for n in names if not n or '/' in n or not n.replace('_', 'a').isalnum()]
    if not names:
        return 'must name at least one node'
    return f'not node names: {bad}' if bad else None


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('device_url', 'http://127.0.0.1:8081',
              'release board base URL, http(s)://host[:port] (no path, no user info); fixed '
              'at start, so the token is never sent to a host named later',
              read_only=True, validator=board_url_problem),
    ParamSpec('token_file', '',
              'path of a file holding the bearer token of the release board, readable only by '
              'its owner (chmod 600); empty: the environment variable SGI_RELEASE_TOKEN, if '
              'set, else no token. The token is never a parameter, logged or published',
              read_only=True),
    ParamSpec('request_timeout_s', 0.5, 'timeout of one HTTP request to the release board',
              's', 0.01, 10.0),
    # The interlocks are fixed at start: none can be loosened under a running rig.
    ParamSpec('imu_silence_timeout_s', 0.5,
              'refuse a release when no imu/data_raw for this long', 's', 0.001, 60.0,
              read_only=True),
    ParamSpec('recorder_status_timeout_s', 3.0,
              'a recorder/status older than this does not count', 's', 0.1, 600.0,
              read_only=True),
    ParamSpec('require_magnet_holding', True,
              'refuse a release without a magnet/hold before it', read_only=True),
    ParamSpec('require_imu', True, 'refuse a release while the IMU is silent', read_only=True),
    ParamSpec('require_gyro_calibration', True,
              'refuse a release without a gyro calibration after the last hold (same '
              'intruder boot_id)', read_only=True),
    ParamSpec('require_recording', True,
              'refuse a release while the recorder is not recording', read_only=True),
    ParamSpec('imu_publishers', ['bridge_node', 'sim_node'],
              'the only node names whose imu/data_raw, imu/time_reference and gyro_bias count; '
              'another publisher on one of them refuses the release', read_only=True,
              validator=_node_names),
    ParamSpec('recorder_publishers', ['recorder_node'],
              'the only node names whose recorder/status counts; another publisher on it '
              'refuses the release', read_only=True, validator=_node_names),
    ParamSpec('diagnostics_period_s', 1.0,
              'period of /diagnostics and of the board health check (read at start)', 's',
              0.05, 60.0),
)
PARAMETERS_BY_NAME = by_name(PARAMETERS)
#: The interlock switches, in the order the start-up line lists them.
INTERLOCK_SWITCHES = ('require_magnet_holding', 'require_imu', 'require_gyro_calibration',
                      'require_recording')


def parameter_problem(name: str, value: object) -> str | None:
    """Why ``value`` is not acceptable for release-node parameter ``name`` (None: fine, or
    not a release-node parameter)."""
    spec = PARAMETERS_BY_NAME.get(name)
    if spec is None:
        return None
    try:
        check(spec, value)
    except ParamValueError as error:
        return str(error)
    return None
