"""``sim_campaign``: a campaign of simulated trials, each through the whole graph (no rclpy).

    sim_campaign CAMPAIGN.yaml --output-dir runs/sim_main [--jobs N] [--resume]

A campaign file is the lab's (``sgi_release.campaign``: ``name``, ``repetitions``,
``conditions``, ``trial``, ...) plus a ``sim:`` block (see ``config/sim_campaign_main.yaml``).
A repetition is another prepared bed: repetition r uses ``sim.bed_seeds[r - 1]`` (also the
IMU noise seed). A ``side_wall: left`` or ``right`` condition (``true``: the ``sim.side_wall``
wall, left by default) is released ``sim.side_wall_gap_m`` from that wall of a walled region,
with its own walled beds
(same seeds); the ``trial:`` block (sgi_release ``TrialConfig``) goes to every trial's
runner (``trial_config.yaml`` in the trial's directory, ``sim_graph_trial --trial-config``).
Every trial is one ``sgi_sim.graph_trial`` run (sim_node, controller_node, recorder_node
and the trial runner as separate processes on sim time) with its OWN
``ROS_DOMAIN_ID`` (one per job slot) and DDS on LOCALHOST, so parallel trials never see each
other; up to ``--jobs`` run at once.

Order: the beds the pending trials need and that are not cached are poured, one
``prepare_bed`` process (one core) per bed, up to ``--jobs`` at once, each printing a progress
line every POUR_PROGRESS_S (prefixed by its seed); a bed's trials start as soon as it is
ready, while other beds still pour (a slot that frees goes to the next pour first, else to the
next trial whose bed is ready). Progress: ``[n/N, ETA ...]`` on every finished trial and every
HEARTBEAT_S, the ETA a list schedule of the measured durations (``SessionEta``; none before
the first trial). Then ``sgi_analysis`` on the campaign's bag folder, a summary table, and
where the bags and the report are. A pour's stderr is kept in ``beds/``.

Directory layout (resumable; the plan / finished-trial rules are the ``sgi_release.campaign``
core's: a trial is finished only when ``trials/<trial_id>.json`` exists and says ``outcome:
ok``)::

    campaign_state.json      the plan's hash (resuming another plan is refused)
    trials/<trial_id>.json   summary of each finished trial (the source of truth)
    bags/<trial_id>/         a finished trial's bag(s), logs and graph_trial output
    partial/<trial_id>/      a trial while it runs (removed and re-run after an interruption)
    failed/<trial_id>.<n>/   a failed trial's directory (re-run by the next --resume)
    invalid/<trial_id>.<n>/  an invalid trial's directory (a controller fault, an incomplete
                             bag: never in the report; the trial is run again at once, at
                             most MAX_INVALID_RERUNS times, then it counts as failed)
    report/                  tables, figures, summary.md of the analysis
    beds/                    each pour's prepare_bed log (the beds are in the bed cache)

Exit codes: 0 every trial finished and the report was written, 1 some trial failed (the
others are kept; ``--resume`` re-runs the failed ones), 2 bad campaign file or arguments,
130 interrupted (finished trials kept; run again with ``--resume``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time

from sgi_common.condition import PlantKind, SideWall
from sgi_common.durable import write_atomic
from sgi_common.process import Supervised
from sgi_common.side_wall import DEFAULT_GAP_M, GAP_MAX_M, WALL_SIDES, gap_is_valid
from sgi_dem.errors import SgiSimError
from sgi_release.campaign import MAX_INVALID_RERUNS
import yaml

PLANTS = tuple(k.value for k in PlantKind)
# plants that run on prepared beds (auto may choose a DEM rung: its beds are poured first)
BED_PLANTS = (PlantKind.DEM.value, PlantKind.AUTO.value)
_SIM_KEYS = {'plant', 'bed_seeds', 'physics_duration_s', 'scene_file', 'trial_timeout_s',
             'side_wall', 'side_wall_gap_m'}
TRIAL_CONFIG_FILE = 'trial_config.yaml'
BAGS_DIR = 'bags'
PARTIAL_DIR = 'partial'
FAILED_DIR = 'failed'
INVALID_DIR = 'invalid'
REPORT_DIR = 'report'
STOP_GRACE_S = 45.0  # graph_trial ends its four processes (SIGINT, then TERM/KILL) in this
SIM_WATCH_S = 5.0    # wall seconds between looks at sim_node's log for a fatal stop
HEARTBEAT_S = 30.0   # wall seconds between progress lines while trials run
POUR_PROGRESS_S = 15.0  # wall seconds between a pouring bed's progress lines


class SimCampaignError(SgiSimError):
    """A simulated campaign file, directory or argument is wrong (the message names it)."""


@dataclass(frozen=True)
class SimSettings:
    """The ``sim:`` block: how each trial is simulated."""

    plant: str = 'dem'                 # dem (prepared bed) | rom | auto | scripted (tests)
    bed_seeds: tuple[int, ...] = ()    # repetition r -> bed_seeds[r - 1]; () -> 0..reps-1
    physics_duration_s: float = 0.8    # sim s of physics after the release, then at rest
    scene_file: str = ''               # scene YAML ('' -> the default scene), absolute
    trial_timeout_s: float = 1800.0    # wall s before one trial is abandoned
    side_wall: str = 'left'            # the wall of the side_wall: true conditions
    side_wall_gap_m: float = DEFAULT_GAP_M  # every walled condition's rim-to-wall gap, m


@dataclass(frozen=True)
class SimCampaign:
    plan: object  # sgi_release.campaign.CampaignPlan
    sim: SimSettings
    source: Path

    def bed_seed(self, repetition: int) -> int:
        return self.sim.bed_seeds[repetition - 1]


def load_sim_campaign(path: Path) -> SimCampaign:
    """Read a campaign YAML with a ``sim:`` block; SimCampaignError names a bad value."""
    from sgi_release.campaign import parse_campaign
    from sgi_release.errors import SgiReleaseError

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SimCampaignError(f'cannot read campaign file {path}: {exc}') from exc
    if not isinstance(data, dict):
        raise SimCampaignError(f'{path}: top level must be a mapping, got {data!r:.80}')
    sim_data = data.pop('sim', None) or {}
    try:
        plan = parse_campaign(data, source=str(path))
        sim = _parse_sim(sim_data, plan.repetitions, path)
        # Again with the sim block's wall (for side_wall: true) and gap (every walled one).
        plan = parse_campaign(data, source=str(path), wall=SideWall(sim.side_wall),
                              wall_gap_m=sim.side_wall_gap_m)
    except SgiReleaseError as exc:
        raise SimCampaignError(str(exc)) from exc
    walled = [c.label() for c in plan.conditions if c.side_wall.present]
    if walled and sim.plant != 'dem':
        raise SimCampaignError(f'{path}: side_wall conditions {walled} need sim.plant dem (the '
                               f'{sim.plant} plant has no walls)')
    return SimCampaign(plan, sim, path)


def _parse_sim(data: object, repetitions: int, path: Path) -> SimSettings:
    if not isinstance(data, dict) or set(data) - _SIM_KEYS:
        raise SimCampaignError(f'{path}: sim must be a mapping of {sorted(_SIM_KEYS)}, '
                               f'got {data!r:.120}')
    plant = data.get('plant', 'dem')
    if plant not in PLANTS:
        raise SimCampaignError(f'{path}: sim.plant must be one of {PLANTS}, got {plant!r}')
    seeds = data.get('bed_seeds', list(range(repetitions)))
    if not isinstance(seeds, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2 ** 31 for s in seeds):
        raise SimCampaignError(f'{path}: sim.bed_seeds must be a list of integers >= 0, '
                               f'got {seeds!r}')
    if len(seeds) != repetitions or len(set(seeds)) != len(seeds):
        raise SimCampaignError(f'{path}: sim.bed_seeds needs {repetitions} distinct seeds '
                               f'(one per repetition), got {seeds!r}')
    duration = _number(data.get('physics_duration_s', 0.8), 'sim.physics_duration_s',
                       0.0, 60.0, path)
    timeout = _number(data.get('trial_timeout_s', 1800.0), 'sim.trial_timeout_s',
                      0.0, 86400.0, path)
    scene = data.get('scene_file', '') or ''
    if not isinstance(scene, str):
        raise SimCampaignError(f'{path}: sim.scene_file must be a path, got {scene!r}')
    if scene:
        scene_path = Path(scene) if Path(scene).is_absolute() else path.parent / scene
        if not scene_path.is_file():
            raise SimCampaignError(f'{path}: sim.scene_file {scene_path} does not exist')
        scene = str(scene_path.resolve())
    side_wall = data.get('side_wall', 'left')
    if side_wall not in WALL_SIDES:
        raise SimCampaignError(f'{path}: sim.side_wall must be one of {WALL_SIDES}, '
                               f'got {side_wall!r}')
    gap = data.get('side_wall_gap_m', 0.01)
    if isinstance(gap, bool) or not isinstance(gap, (int, float)) or not gap_is_valid(gap):
        raise SimCampaignError(f'{path}: sim.side_wall_gap_m must be in [0, {GAP_MAX_M:g}) m, '
                               f'got {gap!r}')
    return SimSettings(plant, tuple(seeds), duration, scene, timeout, side_wall, float(gap))


def _number(value: object, name: str, low: float, high: float, path: Path) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not low < value <= high:
        raise SimCampaignError(f'{path}: {name} must be in ({low}, {high}], got {value!r}')
    return float(value)


def domain_ids(jobs: int, base: int | None = None) -> list[int]:
    """One ROS_DOMAIN_ID per job slot (1..232), next to ``base`` (this process's)."""
    if base is None:
        env = os.environ.get('ROS_DOMAIN_ID', '')
        base = int(env) if env.isdigit() else 1 + os.getpid() % 100
    return [1 + (base + 1 + k) % 232 for k in range(jobs)]


def bed_seeds_needed(campaign: SimCampaign, pending: list) -> tuple[list[int], list[int]]:
    """Seeds of the periodic beds and of the walled beds (side-wall trials) ``pending`` uses."""
    periodic = {campaign.bed_seed(t.repetition) for t in pending
                if not t.condition.side_wall.present}
    walled = {campaign.bed_seed(t.repetition) for t in pending if t.condition.side_wall.present}
    return sorted(periodic), sorted(walled)


def bed_scene(campaign: SimCampaign, walls: bool = False):
    """The scene the campaign's trials pour their beds with (``walls``: the walled region)."""
    from sgi_dem.scene import SceneConfig

    scene = SceneConfig.from_yaml(campaign.sim.scene_file) if campaign.sim.scene_file \
        else SceneConfig().validate()
    return scene.with_changes(periodic_x=False) if walls else scene


@dataclass
class BedJob:
    """One bed a session needs: cached already, or poured by a ``prepare_bed`` process."""

    seed: int
    walls: bool = False
    state: str = 'queued'  # queued | pouring | ready | failed
    started: float = 0.0
    wall_s: float = 0.0
    eta_s: float | None = None  # the pour's own latest estimate of its wall s left ...
    eta_at: float = 0.0         # ... made at this clock time
    failure: str = ''
    proc: subprocess.Popen | None = None

    @property
    def key(self) -> tuple[int, bool]:
        return (self.seed, self.walls)

    @property
    def label(self) -> str:
        return f'bed seed {self.seed}{" (walled)" if self.walls else ""}'


def bed_jobs(campaign: SimCampaign, pending: list) -> list[BedJob]:
    """The beds ``pending`` needs, those already cached marked ready (no process for them)."""
    if campaign.sim.plant not in BED_PLANTS:
        return []
    from sgi_dem.bed import bed_cache_path

    periodic, walled = bed_seeds_needed(campaign, pending)
    jobs = []
    for walls, seeds in ((False, periodic), (True, walled)):
        if not seeds:
            continue
        scene = bed_scene(campaign, walls)
        for seed in seeds:
            cached = bed_cache_path(scene, seed).exists()
            jobs.append(BedJob(seed, walls, state='ready' if cached else 'queued'))
    return jobs


def trial_bed_key(campaign: SimCampaign, trial) -> tuple[int, bool] | None:
    """The (seed, walls) of the bed a trial runs on; None for a plant without beds."""
    if campaign.sim.plant not in BED_PLANTS:
        return None
    return (campaign.bed_seed(trial.repetition), trial.condition.side_wall.present)


def pour_argv(campaign: SimCampaign, job: BedJob) -> list[str]:
    """``prepare_bed`` for one bed, its progress as JSON lines on stdout (one core)."""
    argv = [sys.executable, '-m', 'sgi_dem.cli', 'prepare_bed', '--quiet',
            '--progress-json', '--progress-every', repr(POUR_PROGRESS_S),
            '--seeds', str(job.seed)]
    if campaign.sim.scene_file:
        argv += ['--scene', campaign.sim.scene_file]
    if job.walls:
        argv.append('--walls')
    return argv


# --- the session's ETA (no ROS, no clock of its own: unit-tested with given numbers) --------
def list_schedule(slot_free_s: list[float], jobs: list[tuple[float, float]],
                  slots: int) -> tuple[list[float], float]:
    """Each job's end (wall s from now) and the last end, the jobs started in order, each on
    the first slot free, not before its earliest start.

    slot_free_s: when each busy slot frees (the running jobs' estimated time left, s);
    jobs: (duration s, earliest start s) in the order they will be started (the scheduler's
    rule: a trial cannot start before its bed is ready).
    """
    import heapq

    free = sorted(max(0.0, t) for t in slot_free_s)
    free += [0.0] * max(0, slots - len(free))
    heapq.heapify(free)
    last = max(free) if free else 0.0
    ends = []
    for duration, ready_at in jobs:
        end = max(heapq.heappop(free), ready_at) + duration
        heapq.heappush(free, end)
        ends.append(end)
        last = max(last, end)
    return ends, last


@dataclass
class SessionEta:
    """A session's ETA from what it measured: the finished trials' and pours' wall times.

    A running trial is expected to take the mean finished trial's duration (at least 0 s
    more: a trial running past the mean never makes the estimate grow), a waiting one the
    mean; a running pour its own latest estimate (``prepare_bed``'s progress), a waiting pour
    the mean finished pour, else the running pours' estimated total. The waiting jobs start
    in the scheduler's order (pours first, then the trials, each not before its bed) on
    ``slots`` slots. Before the session's first trial has finished there is no estimate (the
    line says so): a trial's cost depends on the machine, the plant and the load, and no
    stated prior would be better than one measured here.
    """

    slots: int
    trial_s: list[float] = field(default_factory=list)
    pour_s: list[float] = field(default_factory=list)

    def estimate_s(self, trials_running_s: list[float], trials_waiting: list[object],
                   pours_running: dict[object, tuple[float, float | None]],
                   pours_waiting: list[object]) -> float | None:
        """Wall s left, or None when not yet known.

        trials_running_s: elapsed wall s of each running trial; trials_waiting: for each
        trial not started, the key of the bed it needs (None or a ready bed's key: it can
        start now); pours_running: bed key -> (elapsed s, estimate of s left or None);
        pours_waiting: the keys of the beds not started, in order.
        """
        if not self.trial_s or any(left is None for _e, left in pours_running.values()):
            return None
        trial = sum(self.trial_s) / len(self.trial_s)
        if self.pour_s:
            pour = sum(self.pour_s) / len(self.pour_s)
        elif pours_running:
            pour = sum(e + left for e, left in pours_running.values()) / len(pours_running)
        elif pours_waiting:
            return None
        else:
            pour = 0.0
        busy = [max(trial - e, 0.0) for e in trials_running_s]
        bed_ready = {key: left for key, (_e, left) in pours_running.items()}
        busy += list(bed_ready.values())
        ends, _last = list_schedule(busy, [(pour, 0.0)] * len(pours_waiting), self.slots)
        bed_ready.update(zip(pours_waiting, ends, strict=True))
        # Again with the waiting trials behind the pours (the same slots, in the same order).
        jobs = [(pour, 0.0)] * len(pours_waiting)
        jobs += [(trial, bed_ready.get(key, 0.0)) for key in trials_waiting]
        return list_schedule(busy, jobs, self.slots)[1]


def eta_text(done: int, total: int, eta_s: float | None) -> str:
    """``n/N`` and the ETA (or when there will be one)."""
    text = f'{done}/{total}'
    if done >= total:
        return text
    if eta_s is None:
        return text + ', ETA after the first trial'
    return text + f', ETA {int(eta_s // 60)} min {int(eta_s % 60):02d} s'


@dataclass
class _Running:
    trial: object
    started: float
    proc: Supervised | None = None


@dataclass
class CampaignRun:
    """One session of a campaign: runs the pending trials, keeps the finished ones."""

    campaign: SimCampaign
    out: Path
    jobs: int
    say: object = print
    running: dict[str, _Running] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    invalid_reruns: int = 0  # invalid trials run again this session
    durations_s: list[float] = field(default_factory=list)
    clock: object = time.monotonic  # wall clock of the scheduling and the ETA (s)
    beds: list[BedJob] = field(default_factory=list)
    beds_span_s: float = 0.0  # wall s from the session's start to its last bed ready
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stopping: threading.Event = field(default_factory=threading.Event)

    def trial_argv(self, trial, work: Path) -> list[str]:
        """graph_trial's command line for ``trial`` in ``work``; a campaign with a ``trial:``
        block gets it written to ``work/trial_config.yaml`` (kept with the trial's bags)."""
        from dataclasses import asdict

        from sgi_release.trial import TrialConfig

        c, sim = trial.condition, self.campaign.sim
        seed = self.campaign.bed_seed(trial.repetition)
        argv = [sys.executable, '-m', 'sgi_sim.graph_trial',
                '--ballast', str(c.ballast_units), '--mode', c.mode.value,
                '--omega-start-dps', repr(c.omega_start_dps), '--placement', c.placement.value,
                '--plant', sim.plant, '--bed-seed', str(seed), '--seed', str(seed),
                '--scene-file', sim.scene_file,
                '--physics-duration-s', repr(sim.physics_duration_s),
                '--output-dir', str(work), '--timeout-s', repr(sim.trial_timeout_s)]
        if c.side_wall.present:
            argv += ['--side-wall', c.side_wall.value, '--side-wall-gap-m',
                     repr(c.side_wall_gap_m)]
        if self.campaign.plan.trial != TrialConfig():
            config_path = work / TRIAL_CONFIG_FILE
            config_path.write_text(yaml.safe_dump(asdict(self.campaign.plan.trial),
                                                  sort_keys=False))
            argv += ['--trial-config', str(config_path)]
        return argv

    def run_trial(self, trial, domain_id: int) -> dict:
        """Run one trial in ``partial/``; on success move it to ``bags/``, store the summary."""
        from sgi_release.campaign import summary_path
        from sgi_release.errors import SgiReleaseError
        from sgi_release.summary import read_summary_json

        work = self.out / PARTIAL_DIR / trial.trial_id
        shutil.rmtree(work, ignore_errors=True)  # a trial interrupted in an earlier session
        work.mkdir(parents=True)
        env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
               'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
        record = _Running(trial, time.monotonic())
        with self._lock:
            if self._stopping.is_set():
                return {'outcome': 'interrupted'}
            # Own session: a terminal Ctrl-C reaches only this runner, which forwards it.
            record.proc = Supervised.start(self.trial_argv(trial, work), name=trial.trial_id,
                                           log_path=work / 'graph_trial.log', env=env,
                                           new_session=True)
            self.running[trial.trial_id] = record
        stopped_sim = self._wait_watching(record.proc, work / 'logs' / 'sim_node.log')
        code = record.proc.returncode
        record.proc.kill_group()  # nothing of this trial outlives it
        with self._lock:
            del self.running[trial.trial_id]
        wall = time.monotonic() - record.started
        if self._stopping.is_set():
            return {'outcome': 'interrupted'}
        found = sorted(work.glob('trial_*.json'))
        try:
            summary = read_summary_json(found[-1]) if found else None
        except SgiReleaseError as exc:
            summary = {'outcome': 'failed', 'failure': str(exc)}
        if stopped_sim:
            summary = {**(summary or {}), 'outcome': 'failed', 'failed_step': 'sim_node',
                       'failure': stopped_sim}
        if summary is None:
            summary = {'outcome': 'failed', 'failure': f'graph_trial exit code {code}, no '
                       f'summary; see {work / "graph_trial.log"}'}
        summary['sim_campaign'] = {'trial_id': trial.trial_id, 'repetition': trial.repetition,
                                   'bed_seed': self.campaign.bed_seed(trial.repetition),
                                   'plant': self.campaign.sim.plant, 'wall_s': round(wall, 1),
                                   'ros_domain_id': domain_id, 'exit_code': code}
        if summary.get('outcome') == 'invalid':
            # Ran to the end, but no measurement: kept aside, never in bags/ or the report.
            kept = self.out / INVALID_DIR
            kept.mkdir(parents=True, exist_ok=True)
            n = len(list(kept.glob(f'{trial.trial_id}.*'))) + 1
            os.replace(work, kept / f'{trial.trial_id}.{n}')
            return summary
        if summary.get('outcome') != 'ok' or code != 0:
            summary['outcome'] = 'failed'
            failed_dir = self.out / FAILED_DIR
            failed_dir.mkdir(parents=True, exist_ok=True)
            n = len(list(failed_dir.glob(f'{trial.trial_id}.*'))) + 1
            os.replace(work, failed_dir / f'{trial.trial_id}.{n}')
            return summary
        final = self.out / BAGS_DIR / trial.trial_id
        final.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(final, ignore_errors=True)  # left by a session killed before its summary
        os.replace(work, final)
        if isinstance(summary.get('bag'), str):  # the bag moved with its trial directory
            summary['bag'] = summary['bag'].replace(str(work), str(final), 1)
        path = summary_path(self.out, trial)
        path.parent.mkdir(parents=True, exist_ok=True)
        # The trial counts as finished from here on (durably: it survives a power cut).
        write_atomic(path, json.dumps(summary, indent=2) + '\n')
        self.durations_s.append(wall)
        return summary

    @staticmethod
    def _wait_watching(proc: Supervised, sim_log: Path) -> str:
        """Wait for graph_trial; if sim_node reports a fatal stop (a physics guard), end
        the trial at once (the runner would otherwise wait for rest on a frozen clock).
        Returns the sim_node's fatal line, or '' when the trial ended by itself."""
        while True:
            if proc.wait(SIM_WATCH_S) is not None:
                return ''
            try:
                text = sim_log.read_text(errors='replace')
            except OSError:
                continue  # not started yet
            fatal = [line for line in text.splitlines() if '[FATAL]' in line]
            if fatal:
                proc.send(signal.SIGINT)
                if proc.wait(STOP_GRACE_S) is None:
                    proc.kill_group()
                    proc.wait()
                return fatal[0].split(']: ', 1)[-1][:500]

    def pour_bed(self, job: BedJob, events: queue.SimpleQueue) -> None:
        """Pour one bed in a ``prepare_bed`` process; its progress lines go to ``events``
        as they come, then ('bed', job, record or None)."""
        from sgi_dem.bed import PourProgress

        log = self.out / 'beds' / f'prepare_bed_seed{job.seed}{"_walls" * job.walls}.log'
        log.parent.mkdir(parents=True, exist_ok=True)
        record = None
        with self._lock:
            if self._stopping.is_set():
                events.put(('bed', job, None))
                return
            try:
                with open(log, 'wb') as err:
                    # Own session: a terminal Ctrl-C reaches only this runner (it forwards it).
                    job.proc = subprocess.Popen(pour_argv(self.campaign, job),
                                                stdout=subprocess.PIPE, stderr=err,
                                                stdin=subprocess.DEVNULL, text=True,
                                                start_new_session=True)
            except OSError as exc:
                job.failure = f'cannot start prepare_bed: {exc}'
                events.put(('bed', job, None))
                return
        try:
            for line in job.proc.stdout:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue  # not one of prepare_bed's lines (a library's print)
                if isinstance(row, dict) and isinstance(row.get('progress'), dict):
                    events.put(('progress', job, PourProgress(**row['progress'])))
                elif isinstance(row, dict) and row.get('seed') == job.seed:
                    record = row
        finally:
            job.proc.stdout.close()
            code = job.proc.wait()
        if code != 0 or record is None:
            tail = log.read_text(errors='replace').strip()[-500:]
            job.failure = f'prepare_bed exit code {code}: {tail or "no output"} (see {log})'
            record = None
        events.put(('bed', job, record))

    def stop(self) -> None:
        """Forward one SIGINT to every running trial and pour; each ends its processes."""
        self._stopping.set()
        with self._lock:
            procs = [r.proc for r in self.running.values() if r.proc is not None]
            pours = [b.proc for b in self.beds if b.proc is not None and b.proc.poll() is None]
        for proc in procs:
            proc.send(signal.SIGINT)
        for pour in pours:
            pour.terminate()  # a bed half poured is worthless: nothing to wait for
        deadline = time.monotonic() + STOP_GRACE_S
        for proc in procs:
            proc.wait(max(deadline - time.monotonic(), 0.1))
            proc.kill_group()  # whatever of the trial is left (graph_trial or its nodes)
            proc.wait()
        for pour in pours:
            try:
                pour.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                pour.kill()
                pour.wait()

    def _one_trial(self, trial, domain: int) -> dict:
        """Run a trial, again at once when it came out invalid (at most MAX_INVALID_RERUNS)."""
        for rerun in range(MAX_INVALID_RERUNS + 1):
            summary = self.run_trial(trial, domain)
            if summary.get('outcome') != 'invalid':
                return summary
            reasons = '; '.join(str(r) for r in summary.get('invalid_reasons') or [])
            if rerun < MAX_INVALID_RERUNS:
                with self._lock:
                    self.invalid_reruns += 1
                self.say(f'{trial.trial_id} INVALID (not counted: {reasons}): running '
                         f'it again ({rerun + 1} of at most {MAX_INVALID_RERUNS})')
        return {**summary, 'outcome': 'failed', 'failed_step': 'invalid',
                'failure': f'invalid {MAX_INVALID_RERUNS + 1} times: {reasons}'}

    def run(self, pending: list, total: int, done_before: int,
            beds: list[BedJob] | None = None) -> bool:
        """Pour the ``beds`` not ready and run ``pending``, up to ``jobs`` at once (a pour is
        one core, a trial one slot); True if every trial finished.

        A trial starts as soon as its bed is ready, while other beds still pour; a slot that
        frees goes to the next pour first (it unblocks trials), else to the next trial whose
        bed is ready. A bed that fails to pour fails its trials.
        """
        self.beds = list(beds or [])
        by_key = {b.key: b for b in self.beds}
        events: queue.SimpleQueue = queue.SimpleQueue()
        domains = list(domain_ids(self.jobs))
        waiting = list(pending)
        session_start = self.clock()
        eta = SessionEta(self.jobs)
        finished = 0
        busy = 0
        threads: list[threading.Thread] = []
        for job in self.beds:
            if job.state == 'ready':
                self.say(f'{job.label}: cached')

        def bed_of(trial) -> BedJob | None:
            key = trial_bed_key(self.campaign, trial)
            return None if key is None else by_key.get(key)

        def progress() -> str:
            now = self.clock()
            with self._lock:
                running = [now - r.started for r in self.running.values()]
            left = eta.estimate_s(
                running, [None if (b := bed_of(t)) is None or b.state == 'ready' else b.key
                          for t in waiting],
                {b.key: (now - b.started, None if b.eta_s is None
                         else max(b.eta_s - (now - b.eta_at), 0.0))
                 for b in self.beds if b.state == 'pouring'},
                [b.key for b in self.beds if b.state == 'queued'])
            return eta_text(done_before + finished, total, left)

        def start(target, *args) -> None:
            thread = threading.Thread(target=target, args=args, daemon=True)
            threads.append(thread)
            thread.start()

        def trial_thread(trial, domain: int) -> None:
            try:
                summary = self._one_trial(trial, domain)
            except (OSError, SgiSimError) as exc:  # reported as this trial's failure
                summary = {'outcome': 'failed', 'failed_step': 'sim_campaign',
                           'failure': f'{type(exc).__name__}: {exc}'}
            events.put(('trial', trial, summary, domain))

        def fail_trial(trial, why: str) -> None:
            self.failed.append(trial.trial_id)
            self.say(f'[{progress()}] {trial.trial_id} FAILED: {why}')

        try:
            while True:
                while busy < self.jobs and not self._stopping.is_set():
                    bed = next((b for b in self.beds if b.state == 'queued'), None)
                    if bed is not None:
                        bed.state, bed.started = 'pouring', self.clock()
                        self.say(f'{bed.label}: pouring (one core; progress every '
                                 f'{POUR_PROGRESS_S:.0f} s)')
                        start(self.pour_bed, bed, events)
                        busy += 1
                        continue
                    trial = next((t for t in waiting if (b := bed_of(t)) is None
                                  or b.state == 'ready'), None)
                    if trial is None:
                        break
                    waiting.remove(trial)
                    start(trial_thread, trial, domains.pop())
                    busy += 1
                for trial in [t for t in waiting if (b := bed_of(t)) is not None
                              and b.state == 'failed']:
                    waiting.remove(trial)
                    fail_trial(trial, f'its {bed_of(trial).label} could not be poured')
                if busy == 0:
                    break
                try:
                    event = events.get(timeout=HEARTBEAT_S)
                except queue.Empty:
                    with self._lock:
                        now = self.clock()
                        names = [f'{tid} {now - r.started:.0f} s'
                                 for tid, r in self.running.items()]
                    names += [f'{b.label} {now - b.started:.0f} s' for b in self.beds
                              if b.state == 'pouring']
                    self.say(f'[{progress()}] running: {", ".join(names) or "starting"}')
                    continue
                kind = event[0]
                if kind == 'progress':
                    _kind, job, info = event
                    job.eta_s, job.eta_at = info.eta_s, self.clock()
                    self.say(f'{job.label}: {info.text()}')
                elif kind == 'bed':
                    _kind, job, record = event
                    busy -= 1
                    job.proc = None
                    job.wall_s = self.clock() - job.started
                    if record is None:
                        job.state = 'failed'
                        if not self._stopping.is_set():
                            self.say(f'{job.label}: FAILED: {job.failure}')
                        continue
                    job.state = 'ready'
                    eta.pour_s.append(job.wall_s)
                    self.beds_span_s = self.clock() - session_start
                    self.say(f'{job.label}: ready, {record["n_grains"]} grains, phi_2d '
                             f'{record["phi_2d"]}, poured in {job.wall_s:.0f} s wall '
                             f'({record["prep_sim_s"]} s simulated) ({record["path"]})')
                else:
                    _kind, trial, summary, domain = event
                    busy -= 1
                    domains.append(domain)
                    if summary.get('outcome') == 'ok':
                        finished += 1
                        eta.trial_s.append(summary['sim_campaign']['wall_s'])
                        self.say(f'[{progress()}] {trial.trial_id} ok: rotation '
                                 f'{_fmt(summary.get("rotation_deg"))} deg, trial wall '
                                 f'{summary["sim_campaign"]["wall_s"]} s')
                    elif summary.get('outcome') == 'failed':
                        if 'sim_campaign' in summary:
                            eta.trial_s.append(summary['sim_campaign']['wall_s'])
                        self.failed.append(trial.trial_id)
                        self.say(f'[{progress()}] {trial.trial_id} FAILED at '
                                 f'{summary.get("failed_step")}: {summary.get("failure")} '
                                 f'(kept in {self.out / FAILED_DIR})')
        except KeyboardInterrupt:
            # Workers block in proc.wait(): end the trials and pours first.
            self.stop()
            raise
        finally:
            for thread in threads:
                thread.join()
        return not self.failed and not waiting


def _fmt(value: object, digits: int = 1) -> str:
    return f'{value:.{digits}f}' if isinstance(value, (int, float)) else 'n/a'


def summary_table(report) -> list[str]:
    """The report's per-condition lines (mean +- std over the repetitions)."""
    lines = [f'{"condition":<28} {"n":>2} {"rotation deg":>16} {"drift cm":>14} '
             f'{"z_max cm":>14} {"t0 s":>16}']
    for s in report.stats:
        def ms(name: str, digits: int = 1, m=s.metrics) -> str:
            mean, std, n = m[name]
            return 'n/a' if n == 0 else f'{mean:.{digits}f} +- {std:.{digits}f}'

        lines.append(f'{s.label:<28} {s.n:>2} {ms("rotation_deg"):>16} {ms("drift_cm", 2):>14} '
                     f'{ms("z_max_cm", 2):>14} {ms("t0_s", 3):>16}')
    return lines


SESSIONS_FILE = 'sessions.json'
GENERATED_START = '<!-- generated by sim_campaign --results-md: start -->'
GENERATED_END = '<!-- generated by sim_campaign --results-md: end -->'
# The paper's numbers (text of Phys. Fluids 36, 033345): (ballast, mode) -> (rotation deg CCW,
# drift cm, negative = left). Fig. 3(b) gives no numbers in the text beyond the plateau.
PAPER_FIG4 = {
    (2, 'off'): ('~40', '~-1'), (2, 'threshold'): ('~0 (almost fully rectified)', '~0'),
    (1, 'off'): ('>15', '-0.5'), (1, 'threshold'): ('~8', '-0.25'),
    (3, 'off'): ('>60', '-1.8'), (3, 'threshold'): ('~20', '< -0.5'),
    # Methods: "when ballast-free, the device rotates nearly 10 degrees clockwise".
    (0, 'off'): ('~-10 (clockwise)', 'not in the text'),
}
CALIBRATED = (2, 'off')  # the one condition c_plate is calibrated on (docs/SIMULATION.md)


def log_session(out: Path, record: dict) -> None:
    """Append one session's timing to ``sessions.json`` (what RESULTS.md states as run)."""
    path = out / SESSIONS_FILE
    sessions = json.loads(path.read_text()) if path.exists() else []
    sessions.append(record)
    write_atomic(path, json.dumps(sessions, indent=1) + '\n')


def _ms(metrics: dict, name: str, digits: int = 1) -> str:
    mean, std, n = metrics[name]
    return 'n/a' if n == 0 else f'{mean:.{digits}f} ± {std:.{digits}f}'


def results_block(campaign: SimCampaign, out: Path, report, command: str) -> str:
    """The generated part of docs/RESULTS.md: what was run, Fig. 3(b) and Fig. 4 tables."""
    from sgi_release.campaign import plan_trials, summary_path
    from sgi_release.summary import read_summary_json

    plan, sim = campaign.plan, campaign.sim
    walls, seeds_used = [], set()
    for trial in plan_trials(plan):
        path = summary_path(out, trial)
        if path.exists():
            info = read_summary_json(path).get('sim_campaign', {})
            walls.append(float(info.get('wall_s', 0.0)))
            seeds_used.add(info.get('bed_seed'))
    sessions = json.loads((out / SESSIONS_FILE).read_text()) \
        if (out / SESSIONS_FILE).exists() else []
    lines = [GENERATED_START, '',
             f'Command: `{command}` (campaign `{campaign.source.name}`: {plan.name}, '
             f'{len(plan.conditions)} conditions x {plan.repetitions} beds = '
             f'{len(plan_trials(plan))} trials; {len(report.results)} analysed, '
             f'{len(report.unusable)} bag(s) not usable).', '',
             f'- plant: `{sim.plant}`, scene: `{sim.scene_file or "default (scene_default.yaml)"}`'
             f', bed seeds {sorted(s for s in seeds_used if s is not None)} (repetition r = '
             f'bed seed r-1, also the IMU noise seed), {sim.physics_duration_s} s of physics '
             'per trial, rule placement offboard (controller_node), IMU 500 Hz MPU-6050 model.',
             '- wall time per trial (4 processes, lockstep sim time): '
             + (f'mean {sum(walls) / len(walls):.0f} s, max {max(walls):.0f} s'
                if walls else 'n/a') + '.']
    for sess in sessions:
        lines.append(f'- session {sess["utc"]}: {sess["trials_run"]} trial(s) in '
                     f'{sess["trials_wall_s"]:.0f} s wall with --jobs {sess["jobs"]}, beds '
                     f'{sess["beds_wall_s"]:.0f} s (seeds {sess["bed_seeds"]}), '
                     f'{sess["trials_failed"]} failed'
                     + (f', {sess["invalid_reruns"]} invalid run again'
                        if sess.get('invalid_reruns') else '') + '.')
    failed = sorted(p.name for p in (out / FAILED_DIR).glob('*')) \
        if (out / FAILED_DIR).is_dir() else []
    if failed:
        more = ' ...' if len(failed) > 12 else ''
        lines.append(f'- failed trial runs (kept in failed/, re-run by --resume): '
                     f'{len(failed)}: {", ".join(failed[:12])}{more}.')
    # Side-wall conditions share (ballast, mode, omega) with the open-bed ones: own table.
    by_key = {(s.condition.get('ballast_units'), s.condition.get('mode'),
               s.condition.get('omega_start_dps')): s for s in report.stats
              if not s.condition.get('side_wall')}
    walled = [s for s in report.stats if s.condition.get('side_wall')]
    lines += ['', '### Fig. 3(b): total rotation against omega_start (2 ballast units)', '',
              '| condition | n | rotation deg (CCW +) | t0 s | omega at trigger deg/s | paper |',
              '|---|---|---|---|---|---|']
    fig3b = sorted((k for k in by_key if k[0] == 2),
                   key=lambda k: ({'off': 0, 'threshold': 1, 'on': 2}[k[1]], k[2] or 0.0))
    for key in fig3b:
        s = by_key[key]
        in_plateau = key[1] == 'threshold' and 60.0 <= (key[2] or 0.0) <= 80.0
        paper = {'off': '~40 (passive)', 'on': '"ON" bar (no number in the text)'}.get(
            key[1], 'plateau ~0 for 60-80' if in_plateau else 'not in the text')
        mark = ' **(calibration)**' if (key[0], key[1]) == CALIBRATED else ''
        lines.append(f'| {s.label}{mark} | {s.n} | {_ms(s.metrics, "rotation_deg")} | '
                     f'{_ms(s.metrics, "t0_s", 3)} | '
                     f'{_ms(s.metrics, "omega_at_trigger_dps")} | {paper} |')
    lines += ['', '### Fig. 4: final rotation and drift, passive vs the bladder at 70 deg/s', '',
              '| ballast | bladder | n | rotation deg (CCW +) | paper | drift cm (left -) | '
              'paper | z_max cm |', '|---|---|---|---|---|---|---|---|']
    for ballast in (0, 1, 2, 3):
        for mode in ('off', 'threshold'):
            if (ballast, mode) not in PAPER_FIG4:
                continue
            s = next((v for k, v in by_key.items() if k[:2] == (ballast, mode)
                      and (mode == 'off' or k[2] == 70.0)), None)
            if s is None:
                continue
            paper = PAPER_FIG4[(ballast, mode)]
            mark = ' **(calibration)**' if (ballast, mode) == CALIBRATED else ''
            lines.append(f'| {ballast} | {"70 deg/s" if mode == "threshold" else "off"}{mark} '
                         f'| {s.n} | {_ms(s.metrics, "rotation_deg")} | {paper[0]} | '
                         f'{_ms(s.metrics, "drift_cm", 2)} | {paper[1]} | '
                         f'{_ms(s.metrics, "z_max_cm", 2)} |')
    if walled:
        lines += ['', f'### Side wall: released {sim.side_wall_gap_m * 100:g} cm from the '
                  f'{sim.side_wall} wall, bladder on the side away from it', '',
                  '| condition | n | rotation deg (CCW +) | drift cm (left -) | z_max cm | '
                  'paper |', '|---|---|---|---|---|---|']
        for s in walled:
            paper = ('rolls away from the wall' if s.condition.get('mode') == 'off'
                     else 'the rolling away strongly compensated')
            lines.append(f'| {s.label} | {s.n} | {_ms(s.metrics, "rotation_deg")} | '
                         f'{_ms(s.metrics, "drift_cm", 2)} | {_ms(s.metrics, "z_max_cm", 2)} '
                         f'| {paper} (no numbers in the text) |')
    lines += ['', 'Figures (copied from the report): ![Fig. 3b](results/fig3b.png) '
              '![Fig. 4](results/fig4.png)', '', GENERATED_END]
    return '\n'.join(lines)


def write_results_md(path: Path, campaign: SimCampaign, out: Path, report,
                     command: str) -> None:
    """Replace the generated block of ``path`` (hand-written text around it is kept)."""
    block = results_block(campaign, out, report, f'sim_campaign {command}')
    text = path.read_text() if path.exists() else ''
    if GENERATED_START in text and GENERATED_END in text:
        head, rest = text.split(GENERATED_START, 1)
        text = head + block + rest.split(GENERATED_END, 1)[1]
    else:
        text = (text or '# Results\n\n') + block + '\n'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    figures_dir = path.parent / 'results'
    figures_dir.mkdir(exist_ok=True)
    for name in ('fig3b', 'fig4'):
        if name in report.figures:
            shutil.copyfile(report.figures[name], figures_dir / f'{name}.png')


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='sim_campaign', description=__doc__.split('\n\n')[0])
    p.add_argument('campaign', type=Path, help='campaign YAML (config/sim_campaign_main.yaml)')
    p.add_argument('--output-dir', type=Path, required=True,
                   help='campaign directory: trials/, bags/, report/ (resumable)')
    p.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                   help="trials run in parallel (default: the machine's cores)")
    p.add_argument('--resume', action='store_true',
                   help='continue a campaign directory: finished trials are kept, not redone')
    p.add_argument('--no-report', action='store_true', help='skip the analysis report')
    p.add_argument('--results-md', type=Path, default=None,
                   help='also write the generated block of this results note '
                   '(docs/RESULTS.md) and copy fig3b/fig4 next to it (results/)')
    return p


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    ns.argv_text = ' '.join(sys.argv[1:] if argv is None else argv)
    say = lambda text: print(text, flush=True)  # noqa: E731
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ['PYTHONUNBUFFERED'] = '1'
    from sgi_release.campaign import load_state, pending_trials, plan_trials, save_state
    from sgi_release.errors import SgiReleaseError

    out = ns.output_dir.resolve()
    try:
        if ns.jobs < 1:
            raise SimCampaignError(f'--jobs must be >= 1, got {ns.jobs}')
        campaign = load_sim_campaign(ns.campaign)
        plan = campaign.plan
        if (out / 'campaign_state.json').exists() and not ns.resume:
            raise SimCampaignError(f'{out} already holds a campaign: pass --resume to continue '
                                   'it, or choose a new --output-dir')
        save_state(out, load_state(out, plan))  # refuses another plan's directory
    except (SgiSimError, SgiReleaseError) as exc:
        print(f'sim_campaign: {exc}', file=sys.stderr)
        return 2
    trials = plan_trials(plan)
    pending = pending_trials(out, plan)
    done_before = len(trials) - len(pending)
    say(f'campaign {plan.name}: {len(plan.conditions)} condition(s) x {plan.repetitions} '
        f'repetition(s) = {len(trials)} trials, {done_before} already finished, plant '
        f'{campaign.sim.plant}, {min(ns.jobs, max(len(pending), 1))} in parallel; in {out}')
    started = time.monotonic()
    runner = CampaignRun(campaign, out, ns.jobs, say)
    try:
        beds = bed_jobs(campaign, pending)
    except SgiSimError as exc:
        print(f'sim_campaign: {exc}', file=sys.stderr)
        return 2
    to_pour = [b.label for b in beds if b.state == 'queued']
    if to_pour:
        say(f'beds to pour: {", ".join(to_pour)} (one core each, next to the trials of the '
            'beds already ready)')

    def on_term(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    try:
        trials_started = time.monotonic()
        runner.run(pending, len(trials), done_before, beds)
    except SimCampaignError as exc:
        print(f'sim_campaign: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        say('sim_campaign: interrupted; ending the running trials (finished ones are kept)')
        runner.stop()
        say(f'run the same command with --resume to continue ({out})')
        return 130
    trials_wall = time.monotonic() - trials_started
    bed_wall = runner.beds_span_s
    poured = [b for b in beds if b.wall_s > 0.0]
    say(f'trials: {len(pending) - len(runner.failed)} run in {trials_wall:.1f} s wall '
        f'({ns.jobs} job(s)); beds: {len(poured)} poured'
        + (f' ({", ".join(f"{b.wall_s:.0f}" for b in poured)} s each), the last ready '
           f'{bed_wall:.1f} s after the start' if poured else '')
        + f'; total {time.monotonic() - started:.1f} s'
        + (f'; {runner.invalid_reruns} invalid trial(s) run again (in {INVALID_DIR}/)'
           if runner.invalid_reruns else ''))
    log_session(out, {'utc': time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime()),
                      'jobs': ns.jobs, 'trials_run': len(pending) - len(runner.failed),
                      'trials_failed': len(runner.failed),
                      'invalid_reruns': runner.invalid_reruns, 'beds_wall_s': round(bed_wall, 1),
                      'trials_wall_s': round(trials_wall, 1),
                      'bed_seeds': sorted({b.seed for b in beds}),
                      'beds_poured_s': [round(b.wall_s, 1) for b in poured]})
    if not (out / BAGS_DIR).is_dir():
        say(f'no trial has finished yet: no report (see {out / FAILED_DIR})')
    elif not ns.no_report:
        from sgi_analysis.campaign_report import build_report
        from sgi_analysis.errors import AnalysisError

        try:
            report = build_report(out / BAGS_DIR, out / REPORT_DIR)
        except (AnalysisError, OSError) as exc:
            print(f'sim_campaign: report failed: {exc}', file=sys.stderr)
            return 1
        for line in summary_table(report):
            say(line)
        for u in report.unusable:
            say(f'NOT USED {u.bag}: {u.kind}: {u.problem}')
        say(f'report: {out / REPORT_DIR / "summary.md"} (figures '
            f'{", ".join(sorted(report.figures))})')
        if ns.results_md:
            write_results_md(ns.results_md, campaign, out, report, ns.argv_text)
            say(f'results: {ns.results_md} (figures in {ns.results_md.parent / "results"})')
    say(f'bags: {out / BAGS_DIR}; summaries: {out / "trials"}')
    if runner.failed:
        say(f'{len(runner.failed)} trial(s) failed ({", ".join(runner.failed)}): '
            f'see {out / FAILED_DIR}; --resume runs them again')
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
