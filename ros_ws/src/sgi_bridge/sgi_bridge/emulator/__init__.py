"""Emulators of the two SGI ESP32 boards, speaking the firmware contract (1.1) over HTTP.

``IntruderEmulator`` (MPU-6050 samples, pump, calibration, autonomous mode, battery) and
``ReleaseEmulator`` (electromagnet), each with fault knobs switchable at run time. The
boards' rules are the pure models of :mod:`sgi_common.firmware`; the emulators add the clock,
the sensor, HTTP and the faults.
"""

from sgi_bridge.emulator.faults import RowFaults, TransportFaults
from sgi_bridge.emulator.intruder import IntruderEmulator, IntruderEmulatorConfig
from sgi_bridge.emulator.release import ReleaseEmulator, ReleaseEmulatorConfig
from sgi_bridge.stream_check import read_truth_file

__all__ = [
    'IntruderEmulator',
    'IntruderEmulatorConfig',
    'ReleaseEmulator',
    'ReleaseEmulatorConfig',
    'RowFaults',
    'TransportFaults',
    'read_truth_file',
]
