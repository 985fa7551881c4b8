"""The release board's firmware (contract 1.1: unchanged since 1.0) as a pure model.

Time is injected as ``now_us``, the board's ``micros()`` since boot (unwrapped); the model
wraps it into ``t_us``. The magnet is on at boot. Nothing here sleeps or reads a clock.
"""

from __future__ import annotations

from sgi_common.firmware.errors import FirmwareValueError
from sgi_common.firmware.intruder import Reply, error
from sgi_common.firmware.wire import DEVICE_RELEASE, FW_RELEASE, U32_MODULUS


class ReleaseFirmware:
    """The release board: ``boot_id``, the magnet (on at boot), ``t_us``.

    ``boot_id`` is chosen by the caller (the firmware draws it at random at boot).
    """

    def __init__(self, boot_id: str, *, fw: str = FW_RELEASE, t_us_start: int = 0) -> None:
        if not fw:
            raise FirmwareValueError('fw', fw, 'must be a version string')
        self.fw = fw
        self._boot(boot_id, t_us_start)

    def _boot(self, boot_id: str, t_us_start: int) -> None:
        if not (isinstance(boot_id, str) and len(boot_id) == 8
                and all(c in '0123456789abcdef' for c in boot_id)):
            raise FirmwareValueError('boot_id', boot_id, 'must be 8 hex digits')
        if not (isinstance(t_us_start, int) and not isinstance(t_us_start, bool)
                and 0 <= t_us_start < U32_MODULUS):
            raise FirmwareValueError('t_us_start', t_us_start, 'must be in 0..2**32-1')
        self._boot_id = boot_id
        self._t_us_start = t_us_start
        self._magnet_on = True

    @property
    def boot_id(self) -> str:
        return self._boot_id

    @property
    def magnet_on(self) -> bool:
        return self._magnet_on

    def t_us(self, now_us: int) -> int:
        """The ``t_us`` the board reports at ``now_us`` after boot (mod 2**32)."""
        return (self._t_us_start + now_us) % U32_MODULUS

    def reboot(self, boot_id: str, t_us_start: int = 0) -> None:
        """New ``boot_id``, ``t_us`` from ``t_us_start``, magnet on (as at power-up)."""
        self._boot(boot_id, t_us_start)

    def set_magnet(self, on: bool) -> bool:
        """Switch the magnet; True when that changed it."""
        changed = on != self._magnet_on
        self._magnet_on = on
        return changed

    def info(self, now_us: int) -> Reply:
        """``GET /api/v1/info``."""
        return 200, {'ok': True, 'device': DEVICE_RELEASE, 'fw': self.fw,
                     'boot_id': self._boot_id, 't_us': self.t_us(now_us),
                     'magnet_on': self._magnet_on}

    def magnet(self, now_us: int, body: object) -> Reply:
        """``POST /api/v1/magnet`` ``{"on": false}`` releases, ``{"on": true}`` holds."""
        if not isinstance(body, dict):
            return error(400, 'body must be a JSON object')
        on = body.get('on')
        if not isinstance(on, bool):
            return error(400, f'on={on!r} must be true or false')
        self.set_magnet(on)
        return 200, {'ok': True, 'magnet_on': self._magnet_on, 't_us': self.t_us(now_us)}
