"""The SGI boards' firmware, ROS-free: the wire contract and one pure model per board.

- :mod:`~sgi_common.firmware.wire`: the contract's constants and the replies as frozen
  dataclasses (what the bridge's client returns).
- :mod:`~sgi_common.firmware.mpu6050`: true motion (SI) -> MPU-6050 int16 counts.
- :mod:`~sgi_common.firmware.intruder` / :mod:`~sgi_common.firmware.release`: the boards'
  firmware as time-injected state machines whose request handlers answer ``(status, body)``
  as the contract says. The HTTP emulators (``sgi_bridge.emulator``) and the simulation's
  virtual boards (``sgi_sim.virtual_boards``) both drive these models.
"""

from sgi_common.firmware.errors import FirmwareError, FirmwareValueError
from sgi_common.firmware.intruder import (
    Calibration,
    IntruderFirmware,
    IntruderFirmwareConfig,
    Reply,
    SampleOutcome,
    reported_battery_v,
)
from sgi_common.firmware.release import ReleaseFirmware

__all__ = [
    'Calibration',
    'FirmwareError',
    'FirmwareValueError',
    'IntruderFirmware',
    'IntruderFirmwareConfig',
    'ReleaseFirmware',
    'Reply',
    'SampleOutcome',
    'reported_battery_v',
]
