"""Command lines ``intruder_emulator`` and ``release_emulator``.

Every field of the emulator configs (and of their fault knobs) is a flag: ``rate_hz`` ->
``--rate-hz``, transport faults as is (``--latency-ms``, ``--drop-probability``), row faults
with a ``row-`` prefix (``--row-nan-probability``). Prints ``LISTENING http://127.0.0.1:<port>``
(flushed) when ready, runs until SIGINT or SIGTERM, exits 0.

A token is best given as ``--token-file PATH`` (``--release-token-file`` for the release
board the intruder polls): a file only its owner can read (chmod 600), so the token is not on
the command line where ``ps`` shows it. ``--token`` stays for quick manual runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import MISSING, fields
import logging
import signal
import sys
import threading
import types
import typing

from sgi_common.firmware.errors import FirmwareValueError
from sgi_common.secrets import SecretError, read_token_file

from sgi_bridge.emulator.faults import RowFaults, TransportFaults
from sgi_bridge.emulator.intruder import IntruderEmulator, IntruderEmulatorConfig
from sgi_bridge.emulator.release import ReleaseEmulator, ReleaseEmulatorConfig
from sgi_bridge.errors import ConfigValueError
from sgi_bridge.motion import make_motion

_HELP = {
    'port': 'TCP port on 127.0.0.1 (0: any free port, printed on the LISTENING line)',
    'token': 'require "Authorization: Bearer TOKEN" on every request (visible in ps: '
             'prefer --token-file)',
    'release_token': 'token of the --release-board (visible in ps: prefer '
                     '--release-token-file)',
    'rate_hz': 'IMU sample rate, Hz (100, 200, 250, 500, 1000)',
    'gyro_fs_dps': 'gyro full scale, deg/s (250, 500, 1000, 2000)',
    'accel_fs_g': 'accelerometer full scale, g (2, 4, 8, 16)',
    'gyro_bias_dps': "the sensor's gyro offset X Y Z, deg/s (removed by calibrate)",
    'accel_bias_g': 'accelerometer offset X Y Z, g',
    'drift_ppm': 'device clock rate error, ppm (positive: device clock fast)',
    't_us_start': 't_us of the first sample (e.g. 4294000000 to see the 2^32 wrap soon)',
    'truth_file': "CSV of boot_id,seq,host_time_ns,monotonic_ns per sample (the board's steady "
                  'clock: the wall clock at start, advanced by the monotonic clock)',
    'release_board': 'URL of a release board to poll: the magnet opening is t = 0',
    'reboot_at_s': 'reboot once, this many seconds after start',
    'pause_samples_at_s': 'hold /samples requests from this time after start, s',
    'pause_samples_for_s': '... for this long, s (forces a ring overflow)',
    'seed': 'seed of every random draw (noise, boot ids, faults, loop jitter)',
    'loop_jitter': "read each sample when a jittered firmware loop gets to it (contract "
                   "1.1's t_us spacing: most within 0.5 ms of the period, ~1 %% of spacings "
                   'beyond twice it after a stalled loop, then quick catch-up reads; every '
                   'seq exists); off: exactly one period apart',
}


def _flag(name: str, prefix: str = '') -> str:
    return '--' + prefix + name.replace('_', '-')


def _add_fields(parser: argparse.ArgumentParser, cls: type, prefix: str = '',
                skip: Sequence[str] = ()) -> list[tuple[str, str]]:
    """Add one flag per scalar field of dataclass ``cls``; returns (field, dest) pairs."""
    hints = typing.get_type_hints(cls)
    added = []
    for f in fields(cls):
        if f.name in skip or f.default is MISSING:
            continue
        kind = hints[f.name]
        dest = prefix.replace('-', '_') + f.name
        options: dict[str, object] = {'dest': dest, 'default': f.default,
                                      'help': _HELP.get(f.name, f.name.replace('_', ' '))
                                      + f' (default {f.default!r})'}
        args = typing.get_args(kind)
        if kind is bool:
            options['action'] = argparse.BooleanOptionalAction
        elif typing.get_origin(kind) is tuple:
            options.update(nargs=len(args), type=args[0], metavar=('X', 'Y', 'Z')[:len(args)])
        elif isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
            options['type'] = next(a for a in args if a is not type(None))
        else:
            options['type'] = kind
        parser.add_argument(_flag(f.name, prefix), **options)
        added.append((f.name, dest))
    return added


def _fill(cls: type, pairs: list[tuple[str, str]], ns: argparse.Namespace, **extra: object):
    values = {name: getattr(ns, dest) for name, dest in pairs}
    for name, value in values.items():
        if isinstance(value, list):
            values[name] = tuple(value)
    return cls(**values, **extra)


def _add_token_files(parser: argparse.ArgumentParser, names: Sequence[str]) -> None:
    for name in names:
        parser.add_argument(_flag(name + '_file'), dest=name + '_file', default=None,
                            metavar='PATH',
                            help=f'read --{name.replace("_", "-")} from this file (readable '
                                 'only by its owner, chmod 600; the token is not on the '
                                 'command line)')


def _read_token_files(parser: argparse.ArgumentParser, ns: argparse.Namespace,
                      names: Sequence[str]) -> None:
    """Replace each ``<name>`` of ``ns`` with the content of ``--<name>-file`` if given; a
    bad file or both flags at once end the program with one line (exit 2)."""
    for name in names:
        path = getattr(ns, name + '_file')
        if path is None:
            continue
        if getattr(ns, name) is not None:
            parser.error(f'give --{name.replace("_", "-")} or --{name.replace("_", "-")}-file, '
                         'not both')
        try:
            setattr(ns, name, read_token_file(path))
        except SecretError as exc:
            parser.error(str(exc))


def _serve(emulator: IntruderEmulator | ReleaseEmulator) -> int:
    done = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        emulator.start()
    except OSError as exc:  # e.g. the --port is taken
        print(f'cannot listen: {exc}', file=sys.stderr, flush=True)
        return 1
    try:
        print(f'LISTENING {emulator.url}', flush=True)
        while not done.wait(0.5):
            pass
    finally:
        emulator.stop()
    return 0


def build_intruder_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='intruder_emulator',
        description='Emulator of the SGI intruder board (firmware contract 1.1) on 127.0.0.1. '
                    'Prints "LISTENING <url>" when ready; stop with SIGINT/SIGTERM.')
    parser.add_argument('--motion', choices=('rest', 'scripted', 'scripted-reactive'),
                        default='rest', help='motion after the release (default rest)')
    parser.add_argument('--log-level', default='WARNING', type=str.upper,
                        choices=('DEBUG', 'INFO', 'WARNING', 'ERROR'))
    return parser


def intruder_main(argv: Sequence[str] | None = None) -> int:
    """Console script ``intruder_emulator``."""
    parser = build_intruder_parser()
    own = _add_fields(parser, IntruderEmulatorConfig, skip=('transport', 'rows'))
    transport = _add_fields(parser, TransportFaults)
    rows = _add_fields(parser, RowFaults, prefix='row-')
    _add_token_files(parser, ('token', 'release_token'))
    ns = parser.parse_args(argv)
    _read_token_files(parser, ns, ('token', 'release_token'))
    logging.basicConfig(level=ns.log_level.upper(), format='%(levelname)s %(name)s: %(message)s')
    try:
        config = _fill(IntruderEmulatorConfig, own, ns,
                       transport=_fill(TransportFaults, transport, ns),
                       rows=_fill(RowFaults, rows, ns))
        emulator = IntruderEmulator(config, make_motion(ns.motion))
    except (ConfigValueError, FirmwareValueError) as exc:
        parser.error(str(exc))
    return _serve(emulator)


def release_main(argv: Sequence[str] | None = None) -> int:
    """Console script ``release_emulator``."""
    parser = argparse.ArgumentParser(
        prog='release_emulator',
        description='Emulator of the SGI release board (firmware contract 1.1) on 127.0.0.1. '
                    'Prints "LISTENING <url>" when ready; stop with SIGINT/SIGTERM.')
    parser.add_argument('--log-level', default='WARNING', type=str.upper,
                        choices=('DEBUG', 'INFO', 'WARNING', 'ERROR'))
    own = _add_fields(parser, ReleaseEmulatorConfig, skip=('transport',))
    transport = _add_fields(parser, TransportFaults)
    _add_token_files(parser, ('token',))
    ns = parser.parse_args(argv)
    _read_token_files(parser, ns, ('token',))
    logging.basicConfig(level=ns.log_level.upper(), format='%(levelname)s %(name)s: %(message)s')
    try:
        config = _fill(ReleaseEmulatorConfig, own, ns,
                       transport=_fill(TransportFaults, transport, ns))
        emulator = ReleaseEmulator(config)
    except (ConfigValueError, FirmwareValueError) as exc:
        parser.error(str(exc))
    return _serve(emulator)


if __name__ == '__main__':
    sys.exit(intruder_main())
