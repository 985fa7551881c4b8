"""One simulated trial through the whole lab graph: the README's first command (no rclpy).

Starts, each as its own process (the installed executables, what ``ros2 run`` runs):
``sim_node`` (``interface:=topics``: it plays the intruder and release boards and the bridge
and release nodes' topics/services, DEM plant by default), ``controller_node``,
``recorder_node`` and the ``trial`` runner, all on sim time (``use_sim_time:=true``,
``/clock`` from sim_node). The runner calibrates the gyro, arms the controller, starts the
bag, releases, waits until the intruder is at rest, disarms, stops the bag and prints the
summary. Every process is ended by its pid at the end. Exit code: the runner's.

    python -m sgi_sim.graph_trial --ballast 2 --omega-start-dps 70 --output-dir runs/sim
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import re
import signal
import sys
import time

from sgi_common.condition import Mode, Placement, PlantKind, SideWall
from sgi_common.process import ProcessError, Supervised
from sgi_common.side_wall import DEFAULT_GAP_M, GAP_MAX_M, WALL_SIDES, gap_is_valid

STOP_GRACE_S = 10.0  # each process, after SIGINT and again after SIGTERM

EXTRA_TOPICS = ['sim/bladder_torque', 'sim/bladder_radius', 'sim/twist']
RECORDED_TOPICS = [
    'imu/data_raw', 'battery', 'pump/duty', 'pump/command', 'autonomous/triggered',
    'gyro_bias', '/diagnostics', 'controller/trigger', 'controller/state', 'release',
    'trial/events', 'trial/metadata', 'sim/pose', 'sim/torque', '/clock', *EXTRA_TOPICS]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='sim_graph_trial', description=__doc__.split('\n\n')[0])
    p.add_argument('--ballast', type=int, default=2, help='ballast units (0..3, the rig)')
    p.add_argument('--mode', choices=[m.value for m in Mode], default=Mode.THRESHOLD.value)
    p.add_argument('--omega-start-dps', type=float, default=70.0, help='threshold, deg/s')
    p.add_argument('--placement', choices=[q.value for q in Placement],
                   default=Placement.OFFBOARD.value)
    p.add_argument('--plant', choices=[k.value for k in PlantKind], default=PlantKind.DEM.value)
    p.add_argument('--rung', default='default',
                   help='numerics of the DEM plant (sim_node dem.rung: a rung of the fidelity '
                        'ladder, sgi_dem.ladder.RUNGS)')
    p.add_argument('--tolerance-rotation-deg', type=float, default=5.0,
                   help='--plant auto: largest accepted error of the final rotation, deg')
    p.add_argument('--error-table', default='',
                   help="--plant auto: the ladder's error table (default: the package's)")
    p.add_argument('--bed-seed', type=int, default=0, help='prepared bed (cached) seed')
    p.add_argument('--scene-file', default='', help='scene YAML (default scene if empty)')
    p.add_argument('--side-wall', choices=WALL_SIDES, default=None,
                   help='release next to a vertical wall that side (a walled region: its own '
                        'beds, prepare_bed --walls; bladder mirrored away from the wall); the '
                        "trial's condition metadata records the side")
    p.add_argument('--side-wall-gap-m', type=float, default=DEFAULT_GAP_M,
                   help=f'rim-to-wall gap at the release, m, in [0, {GAP_MAX_M:g}) '
                        '(with --side-wall)')
    p.add_argument('--trial-config', type=Path, default=None,
                   help="YAML of the trial runner's settings (sgi_release TrialConfig: "
                        "settle, timeouts, bag_tail; config/trial.yaml's keys), passed to it "
                        'as trial --config')
    p.add_argument('--physics-duration-s', type=float, default=0.8,
                   help='sim seconds of physics after the release (then at rest)')
    p.add_argument('--seed', type=int, default=0, help='IMU noise seed')
    p.add_argument('--threads', type=int, default=1,
                   help="the DEM engine's numba threads (sim_node dem.threads; results are "
                        'bit-identical for any count)')
    p.add_argument('--output-dir', type=Path, default=Path('runs/sim'),
                   help='bags/, logs/ and the summary JSON go here')
    p.add_argument('--imu-silence-timeout-s', type=float, default=None,
                   help="controller's IMU silence timeout, s of SIM time (default: the "
                        "controller's own, the lab's 0.1 s; the lockstep sends /clock past a "
                        'sample only after the controller acknowledged it, so its clock cannot '
                        'run ahead of its samples)')
    p.add_argument('--max-inflation-s', type=float, default=None,
                   help="controller's bladder protection, s of SIM time of pump-on (default: "
                        "the controller's own, the lab's 2 s; mode on inflates for the trial's "
                        'on_inflate_s before the release)')
    p.add_argument('--timeout-s', type=float, default=3600.0,
                   help='wall seconds before the whole run is abandoned')
    return p


def executable(package: str, name: str) -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(package)) / 'lib' / package / name


def ros_argv(package: str, name: str, params: dict, *args: str) -> list[str]:
    argv = [str(executable(package, name)), *args, '--ros-args']
    for key, value in params.items():
        if isinstance(value, bool):
            text = 'true' if value else 'false'
        elif isinstance(value, list):
            text = '[' + ','.join(f"'{v}'" for v in value) + ']'
        elif value == '':
            text = "''"  # an empty override must be quoted for rcl's parser
        else:
            text = str(value)
        argv += ['-p', f'{key}:={text}']
    return argv


def check_args(ns: argparse.Namespace) -> None:
    """Refuse what the graph would only reject minutes later (a bed poured): RuntimeError."""

    if not gap_is_valid(ns.side_wall_gap_m):
        raise RuntimeError(f'--side-wall-gap-m {ns.side_wall_gap_m!r} not in '
                           f'[0, {GAP_MAX_M:g}) m')
    if ns.side_wall is not None and ns.plant != PlantKind.DEM:
        raise RuntimeError(f'--side-wall {ns.side_wall} needs the DEM plant (--plant '
                           f'{ns.plant} has no walls)')
    if ns.trial_config is not None:
        from sgi_release.errors import SgiReleaseError
        from sgi_release.trial_config import load_trial_config

        try:
            load_trial_config(ns.trial_config)
        except SgiReleaseError as error:
            raise RuntimeError(f'--trial-config: {error}') from error


def sim_node_params(ns: argparse.Namespace) -> dict:
    """sim_node's parameters for this trial (topics interface, lockstep with the controller)."""
    return {
        'interface': 'topics', 'plant': ns.plant, 'dem.ballast': ns.ballast,
        'dem.bed_seed': ns.bed_seed, 'dem.scene_file': ns.scene_file,
        'dem.side_wall': ns.side_wall or SideWall.NONE.value,
        'dem.side_wall_gap_m': ns.side_wall_gap_m,
        'physics_duration_s': ns.physics_duration_s, 'seed': ns.seed,
        'dem.threads': ns.threads, 'dem.rung': ns.rung,
        'auto.tolerance_rotation_deg': ns.tolerance_rotation_deg,
        'auto.error_table_file': ns.error_table,
        # No sample before the controller's ack publisher is seen: otherwise a sim that
        # has not discovered it yet free-runs, and a loaded controller misses the crossing.
        'lockstep_wait_for_acker': True}


def controller_params(ns: argparse.Namespace, sim_time: dict) -> dict:
    """controller_node's parameters: the lab's defaults unless the command line sets them."""
    params = {**sim_time, 'placement': ns.placement, 'bridge_node': 'sim_node'}
    if ns.imu_silence_timeout_s is not None:
        params['imu_silence_timeout_s'] = ns.imu_silence_timeout_s
    if ns.max_inflation_s is not None:
        params['max_inflation_s'] = ns.max_inflation_s
    return params


def trial_runner_args(ns: argparse.Namespace, out: Path) -> list[str]:
    """The trial runner's arguments: the condition (its metadata in the bag) and settings."""
    args = ['--ballast', str(ns.ballast), '--mode', ns.mode,
            '--omega-start-dps', str(ns.omega_start_dps), '--placement', ns.placement,
            '--output-dir', str(out)]
    if ns.side_wall is not None:
        args += ['--side-wall', ns.side_wall]  # the bag's condition names the wall
    if ns.trial_config is not None:
        args += ['--config', str(Path(ns.trial_config).resolve())]
    return args


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        check_args(ns)
    except RuntimeError as error:
        print(f'sim_graph_trial: {error}', file=sys.stderr)
        return 2
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 200))
    os.environ['PYTHONUNBUFFERED'] = '1'
    os.environ['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    out = ns.output_dir.resolve()
    logs = out / 'logs'
    logs.mkdir(parents=True, exist_ok=True)
    sim_time = {'use_sim_time': True}
    procs: list[Supervised] = []

    def start(name: str, argv_: list[str], log: bool = True) -> Supervised:
        proc = Supervised.start(argv_, name=name,
                                log_path=logs / f'{name}.log' if log else None)
        procs.append(proc)
        return proc

    started = time.monotonic()

    def on_term(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}; logs in {logs}', flush=True)
        sim = start('sim_node', ros_argv('sgi_sim', 'sim_node', sim_node_params(ns)))
        print('sim_node starting (a bed not yet cached is prepared first: minutes)', flush=True)
        try:
            sim.wait_for_output(re.escape('sim_node ready'), ns.timeout_s)
        except ProcessError as error:
            raise RuntimeError(f'{error.args[0].splitlines()[0]}; see {sim.log_path}') from None
        start('controller_node', ros_argv('sgi_control', 'controller_node',
                                          controller_params(ns, sim_time)))
        start('recorder_node', ros_argv(
            'sgi_recording', 'recorder_node', {**sim_time, 'output_dir': str(out / 'bags'),
                                             'topics': RECORDED_TOPICS}))
        # The runner prints its summary here (this program's output), not to a log.
        trial = start('trial', ros_argv('sgi_release', 'trial', sim_time,
                                        *trial_runner_args(ns, out)), log=False)
        left = ns.timeout_s - (time.monotonic() - started)
        code = trial.wait(max(left, 1.0))
        if code is None:
            print(f'sim_graph_trial: abandoned after {ns.timeout_s} s', file=sys.stderr)
            code = 1
        print(f'wall time {time.monotonic() - started:.1f} s; bags in {out / "bags"}',
              flush=True)
        return code
    except RuntimeError as error:
        print(f'sim_graph_trial: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('sim_graph_trial: interrupted; ending every process', file=sys.stderr)
        return 130
    finally:
        for proc in reversed(procs):
            proc.stop(STOP_GRACE_S)


if __name__ == '__main__':
    sys.exit(main())
