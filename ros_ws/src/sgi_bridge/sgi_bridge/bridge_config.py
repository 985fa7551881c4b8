"""The bridge node's parameters: one table of names, defaults, units and ranges, plus checks.

ROS-free so the checks are unit-testable; ``bridge_node`` declares :data:`PARAMETERS` with
:func:`sgi_common.ros.parameters.declare`, which refuses bad values with the reason (never
clamped). ``config/bridge_node.yaml`` must hold exactly the defaults (a test compares them).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from sgi_common.firmware.wire import (
    MAX_ON_MAX_MS,
    MAX_ON_MIN_MS,
    PUMP_LEASE_MAX_MS,
    PUMP_LEASE_MIN_MS,
    board_url_problem,
)
from sgi_common.params import ParamSpec, ParamValueError, by_name, check


def _check_frame_id(frame_id: str) -> str | None:
    return None if frame_id.strip() else 'must not be empty'


def _check_max_on_ms(max_on_ms: int) -> str | None:
    if max_on_ms != 0 and max_on_ms < MAX_ON_MIN_MS:
        return f'must be 0 (no limit) or in [{MAX_ON_MIN_MS}, {MAX_ON_MAX_MS}] ms'
    return None


PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('device_url', 'http://127.0.0.1:8080',
              'Base URL of the intruder board, http://host[:port] (no path, no user info)',
              read_only=True, validator=board_url_problem),
    ParamSpec('token_file', '',
              'Path of a file holding the bearer token of the board, readable only by its '
              'owner (chmod 600); empty: the environment variable SGI_INTRUDER_TOKEN, if set, '
              'else no token. The token is never a parameter, logged or published',
              read_only=True),
    ParamSpec('poll_period_s', 0.01,
              'Pause between /samples polls when the last reply was not full (0: back to back)',
              's', 0.0, 1.0),
    ParamSpec('request_timeout_s', 0.3, 'Timeout of every HTTP request', 's', 0.01, 10.0,
              read_only=True),
    ParamSpec('max_samples_per_request', 1024, 'max= of each /samples request', 'samples',
              1, 1024),
    ParamSpec('frame_id', 'sgi_imu', 'frame_id of imu/data_raw', read_only=True,
              validator=_check_frame_id),
    ParamSpec('sync_period_s', 0.1,
              'Period of the GET /info clock-sync exchanges (also battery/pump state)', 's',
              0.02, 5.0),
    ParamSpec('calibration_samples', 256,
              'Gyro readings averaged by calibrate_gyro (POST /calibrate)', 'samples', 16, 2048),
    ParamSpec('autonomous.omega_start_dps', 70.0,
              'Autonomous mode threshold |gz| that turns the pump on', 'deg/s', 0.0, 2000.0),
    ParamSpec('autonomous.duty', 1.0, 'Autonomous mode pump PWM duty', '', 0.0, 1.0),
    ParamSpec('autonomous.latch', True,
              'Autonomous mode: keep the pump on once triggered (false: off below threshold)'),
    ParamSpec('autonomous.max_on_ms', 0,
              'Autonomous mode: the board turns the pump it started off again after this '
              'long (contract 1.1 max_on_ms, 10..10000; 0: no limit). The controller sets it '
              'from its max_inflation_s at arm', 'ms', 0, MAX_ON_MAX_MS,
              validator=_check_max_on_ms),
    ParamSpec('pump_lease_ms', 1500,
              'Lease of every nonzero pump duty (contract 1.1 lease_ms): the board turns the '
              'pump off itself when the bridge did not renew it for this long (renewed every '
              'quarter of it while the claiming controller is alive and armed)', 'ms',
              PUMP_LEASE_MIN_MS, PUMP_LEASE_MAX_MS, read_only=True),
    ParamSpec('controller_heartbeat_timeout_s', 1.0,
              'No controller/heartbeat of the pump claim for this long -> the claim ends and '
              'the pump is switched off at once', 's', 0.15, 5.0),
    ParamSpec('pump_off_timeout_s', 2.0,
              'How long the bridge, stopping, keeps retrying pump off until the board reports '
              'duty 0 (while it runs it retries without end)', 's', 0.1, 30.0),
    ParamSpec('diagnostics_period_s', 1.0, 'Period of /diagnostics', 's', 0.05, 60.0),
    ParamSpec('silence_timeout_s', 0.5,
              'No new sample for this long while the link is up -> diagnostics WARN', 's',
              0.05, 60.0),
    ParamSpec('publish_time_reference', True,
              'Also publish imu/time_reference (sensor_msgs/TimeReference) per sample: the '
              'device clock and boot_id:seq of each imu/data_raw stamp'),
)
PARAMETERS_BY_NAME = by_name(PARAMETERS)


def check_parameter(name: str, value: object) -> str | None:
    """Return why ``value`` is not acceptable for ``name``, or None if it is (or not ours)."""
    spec = PARAMETERS_BY_NAME.get(name)
    if spec is None:
        return None  # not ours (e.g. use_sim_time): rclpy handles it
    try:
        check(spec, value)
    except ParamValueError as error:
        return str(error)
    return None


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    """The parameter values the worker uses (attribute = parameter name, dots -> _)."""

    device_url: str = 'http://127.0.0.1:8080'
    token_file: str = ''
    #: Not a parameter: read from ``token_file`` or $SGI_INTRUDER_TOKEN by the node
    #: (sgi_common.secrets); '' for none.
    token: str = ''
    poll_period_s: float = 0.01
    request_timeout_s: float = 0.3
    max_samples_per_request: int = 1024
    frame_id: str = 'sgi_imu'
    sync_period_s: float = 0.1
    calibration_samples: int = 256
    autonomous_omega_start_dps: float = 70.0
    autonomous_duty: float = 1.0
    autonomous_latch: bool = True
    autonomous_max_on_ms: int = 0
    pump_lease_ms: int = 1500
    controller_heartbeat_timeout_s: float = 1.0
    pump_off_timeout_s: float = 2.0
    diagnostics_period_s: float = 1.0
    silence_timeout_s: float = 0.5
    publish_time_reference: bool = True

    def __repr__(self) -> str:
        # The token never appears in a repr (and so in no log line built from one).
        shown = ', '.join(f'{f.name}={getattr(self, f.name)!r}' for f in fields(self)
                          if f.name != 'token')
        return f'BridgeConfig({shown}, token={"set" if self.token else "none"})'

    @classmethod
    def from_parameters(cls, values: dict[str, object], token: str = '') -> BridgeConfig:
        """Build from ``{parameter name: value}`` (other names ignored) and the token read
        from the token file or environment; a bad value raises
        :class:`~sgi_common.params.ParamValueError` (a ValueError) naming it."""
        kwargs = {name.replace('.', '_'): check(PARAMETERS_BY_NAME[name], value)
                  for name, value in values.items() if name in PARAMETERS_BY_NAME}
        return cls(**kwargs, token=token)
