"""Campaigns: repetitions x conditions, manual steps, progress, resume (no ROS).

A campaign directory holds ``campaign_state.json`` (the plan's hash and the manual-step
counters) and ``trials/<trial_id>.json`` (each finished trial's summary). A trial counts as
finished only when its summary file exists and says ``outcome: ok``: that file is the
source of truth on resume, so an interruption at any point (Ctrl-C during a trial, a crash
between the summary and the state update) neither redoes nor loses a finished trial. A
failed trial's summary is moved to ``failed/`` and the trial is run again.

An ``invalid`` trial (it ran, but a controller fault or an incomplete bag means its numbers
are no measurement: the summary's ``invalid_reasons``) never counts as finished, so nothing
downstream averages it in: its summary is moved to ``invalid/`` and the trial is run again
at once, up to ``max_invalid_reruns`` times per trial (default
:data:`MAX_INVALID_RERUNS`), also with ``--yes``; past that it counts as a failure. Every
rerun is counted (``CampaignState.invalid_reruns``, the closing line).

The manual steps follow the paper's METHODS: refill the bed before every trial (the funnel
protocol), set the ballast when it changes, replace the battery every 3 trials, or earlier
when the last summary's battery voltage is below ``battery_low_v``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
import hashlib
import json
import math
import os
from pathlib import Path

from sgi_common.condition import SideWall, TrialCondition
from sgi_common.durable import write_atomic
from sgi_common.side_wall import DEFAULT_GAP_M
import yaml

from sgi_release.errors import CampaignConfigError, CampaignStateError, SgiReleaseError
from sgi_release.summary import read_summary_json
from sgi_release.trial import TrialConfig, lab_condition

STATE_FILE = 'campaign_state.json'
TRIALS_DIR = 'trials'
FAILED_DIR = 'failed'
INVALID_DIR = 'invalid'
MAX_INVALID_RERUNS = 2  # per trial and session: a rig that keeps faulting needs a person
_CONDITION_KEYS = {'ballast_units', 'mode', 'omega_start_dps', 'placement', 'side_wall'}
_TOP_KEYS = {'name', 'repetitions', 'battery_swap_every', 'battery_low_v', 'placement',
             'trial', 'conditions'}


@dataclass(frozen=True, slots=True)
class CampaignPlan:
    """What to run: every condition ``repetitions`` times, in the listed order."""

    name: str
    conditions: tuple[TrialCondition, ...]
    repetitions: int = 10
    battery_swap_every: int = 3
    battery_low_v: float = 7.4
    trial: TrialConfig = field(default_factory=TrialConfig)


@dataclass(frozen=True, slots=True)
class PlannedTrial:
    index: int  # 0-based position in the campaign
    repetition: int  # 1-based within its condition
    condition: TrialCondition
    trial_id: str


def load_campaign(path: Path) -> CampaignPlan:
    """Read and validate a campaign YAML (see ``config/campaign_example.yaml``)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CampaignConfigError(f'cannot read campaign file {path}: {exc}') from exc
    return parse_campaign(data, source=str(path))


def parse_campaign(data: object, source: str = '<campaign>',
                   wall: SideWall = SideWall.LEFT,
                   wall_gap_m: float = DEFAULT_GAP_M) -> CampaignPlan:
    """Validate a campaign mapping; a list of ``omega_start_dps`` expands to conditions.

    A condition's ``side_wall`` is ``none``, ``left`` or ``right``; ``true`` (a campaign file
    from before walls had a side) means ``wall``. Every walled condition is released
    ``wall_gap_m`` (m, rim to wall) from its wall.
    """
    if not isinstance(data, dict):
        raise CampaignConfigError(f'{source}: top level must be a mapping, got {data!r:.80}')
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise CampaignConfigError(f'{source}: unknown keys {sorted(unknown)}')
    repetitions = _positive_int(data.get('repetitions', 10), 'repetitions', source)
    swap = _positive_int(data.get('battery_swap_every', 3), 'battery_swap_every', source)
    low = data.get('battery_low_v', 7.4)
    if isinstance(low, bool) or not isinstance(low, (int, float)) or not math.isfinite(low) \
            or not 0 < low < 20:
        raise CampaignConfigError(f'{source}: battery_low_v must be in (0, 20) V, got {low!r}')
    trial_data = data.get('trial') or {}
    try:
        trial_config = replace(TrialConfig(), **trial_data).validate()
    except (TypeError, SgiReleaseError) as exc:
        raise CampaignConfigError(f'{source}: trial settings {trial_data!r}: {exc}') from exc
    default_placement = data.get('placement', 'offboard')
    entries = data.get('conditions')
    if not isinstance(entries, list) or not entries:
        raise CampaignConfigError(f'{source}: conditions must be a non-empty list')
    conditions: list[TrialCondition] = []
    for number, entry in enumerate(entries, start=1):
        if not isinstance(entry, dict) or set(entry) - _CONDITION_KEYS:
            raise CampaignConfigError(
                f'{source}: condition {number} {entry!r} must be a mapping of '
                f'{sorted(_CONDITION_KEYS)}')
        empty = sorted(key for key, value in entry.items() if value == [])
        if empty:
            # An empty list expanded to no trials at all: the condition vanished silently.
            raise CampaignConfigError(
                f'{source}: condition {number}: {", ".join(empty)} is an empty list (it '
                'would run no trial of this condition); give at least one value')
        omegas = entry.get('omega_start_dps', 70.0)
        for omega in omegas if isinstance(omegas, list) else [omegas]:
            fields = {'placement': default_placement, **entry, 'omega_start_dps': omega}
            if fields.get('side_wall') is True:
                fields['side_wall'] = wall
            if fields.get('side_wall') not in (None, False, SideWall.NONE, 'none'):
                fields['side_wall_gap_m'] = wall_gap_m
            try:
                conditions.append(lab_condition(**fields))
            except SgiReleaseError as exc:
                raise CampaignConfigError(f'{source}: condition {number}: {exc}') from exc
    labels = [c.label() for c in conditions]
    duplicates = sorted({x for x in labels if labels.count(x) > 1})
    if duplicates:
        raise CampaignConfigError(f'{source}: conditions listed twice: {duplicates}')
    return CampaignPlan(str(data.get('name', 'campaign')), tuple(conditions), repetitions,
                        swap, float(low), trial_config)


def _positive_int(value: object, name: str, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1000:
        raise CampaignConfigError(f'{source}: {name} must be an integer 1..1000, got {value!r}')
    return value


def plan_trials(plan: CampaignPlan) -> list[PlannedTrial]:
    """Every trial in run order: condition by condition (ballast changes rarely)."""
    trials = []
    for condition in plan.conditions:
        for repetition in range(1, plan.repetitions + 1):
            index = len(trials)
            trial_id = f'{index + 1:03d}_{condition.label()}_r{repetition:02d}'
            trials.append(PlannedTrial(index, repetition, condition, trial_id))
    return trials


def plan_hash(plan: CampaignPlan) -> str:
    """Identity of the trial list (ids and conditions), to refuse resuming another plan."""
    text = json.dumps([[t.trial_id, _identity(t.condition)] for t in plan_trials(plan)],
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _identity(condition: TrialCondition) -> dict:
    """What a plan's hash covers of a condition.

    The fields a campaign file sets, in the form they had before walls had a side (a bool,
    a left wall being ``true``) and before the duty was a condition field: a campaign
    directory started then is resumed by the same file. A right wall and a duty below 1
    enter as themselves. The gap is the campaign's setting, not part of the trial list.
    """
    identity = {'ballast_units': condition.ballast_units, 'mode': condition.mode.value,
                'omega_start_dps': condition.omega_start_dps,
                'placement': condition.placement.value,
                'side_wall': (condition.side_wall.value if condition.side_wall is SideWall.RIGHT
                              else condition.side_wall is SideWall.LEFT)}
    if condition.duty != 1.0:
        identity['duty'] = condition.duty
    return identity


@dataclass(slots=True)
class CampaignState:
    """Counters for the manual steps; finished trials are read from the summary files."""

    plan_hash: str
    trials_on_battery: int = 0
    ballast_units: int | None = None
    side_wall: str | None = None  # the SideWall the release point is set up for
    last_battery_v: float | None = None
    battery_swaps: int = 0
    invalid_reruns: int = 0  # invalid trials run again (over every session)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}


def summary_path(campaign_dir: Path, trial: PlannedTrial) -> Path:
    return Path(campaign_dir) / TRIALS_DIR / f'{trial.trial_id}.json'


def is_finished(campaign_dir: Path, trial: PlannedTrial) -> bool:
    """True when the trial's summary is stored and says it succeeded."""
    path = summary_path(campaign_dir, trial)
    if not path.is_file():
        return False
    try:
        return read_summary_json(path).get('outcome') == 'ok'
    except SgiReleaseError:
        return False


def pending_trials(campaign_dir: Path, plan: CampaignPlan) -> list[PlannedTrial]:
    return [t for t in plan_trials(plan) if not is_finished(campaign_dir, t)]


def load_state(campaign_dir: Path, plan: CampaignPlan) -> CampaignState:
    """The directory's state, or a new one; CampaignStateError if it is another plan's."""
    path = Path(campaign_dir) / STATE_FILE
    wanted = plan_hash(plan)
    if not path.exists():
        return CampaignState(wanted)
    try:
        data = json.loads(path.read_text())
        state = CampaignState(**data)
        if state.side_wall is not None:  # a bool in state files from before walls had a side
            state.side_wall = SideWall.parse(state.side_wall).value
    except (OSError, ValueError, TypeError) as exc:
        raise CampaignStateError(f'unreadable campaign state {path}: {exc}') from exc
    if state.plan_hash != wanted:
        raise CampaignStateError(
            f"{path} belongs to plan {state.plan_hash}, not to this file's plan {wanted}: "
            'use a new campaign directory')
    return state


def save_state(campaign_dir: Path, state: CampaignState) -> None:
    path = Path(campaign_dir) / STATE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    # Temp file, fsync, rename, fsync of the directory: the state survives a power cut.
    write_atomic(path, json.dumps(state.to_dict(), indent=2) + '\n')


@dataclass(frozen=True, slots=True)
class ManualStep:
    kind: str  # 'battery' | 'ballast' | 'side_wall' | 'refill'
    text: str


def manual_steps(trial: PlannedTrial, state: CampaignState, plan: CampaignPlan
                 ) -> list[ManualStep]:
    """What the operator does before ``trial``, in the order to do it."""
    steps = []
    low = state.last_battery_v is not None and state.last_battery_v < plan.battery_low_v
    if state.trials_on_battery >= plan.battery_swap_every or low:
        why = (f'last reading {state.last_battery_v:.2f} V < {plan.battery_low_v} V' if low
               else f'{state.trials_on_battery} trials on this battery')
        steps.append(ManualStep('battery', f'Replace the intruder battery with a charged one '
                                f'({why})'))
    c = trial.condition
    if state.ballast_units != c.ballast_units:
        steps.append(ManualStep('ballast', f'Set the ballast to {c.ballast_units} unit(s) of '
                                '21.64 g on the left half'))
    if state.side_wall != c.side_wall.value:
        steps.append(ManualStep('side_wall', f'Move the release point next to the '
                                f'{c.side_wall.value} side wall' if c.side_wall.present
                                else 'Move the release point to the cell centre'))
    steps.append(ManualStep('refill', 'Refill the bed (funnel protocol, ~40 cm), hang the '
                            'intruder on the magnet, keep it still'))
    return steps


def apply_manual_steps(state: CampaignState, trial: PlannedTrial,
                       done: Iterable[ManualStep]) -> None:
    """Update the counters once the operator has confirmed ``done``."""
    for step in done:
        if step.kind == 'battery':
            state.trials_on_battery = 0
            state.last_battery_v = None
            state.battery_swaps += 1
        elif step.kind == 'ballast':
            state.ballast_units = trial.condition.ballast_units
        elif step.kind == 'side_wall':
            state.side_wall = trial.condition.side_wall.value


def record_trial(state: CampaignState, summary: dict) -> None:
    """A trial ran on the current battery (finished or not: it drew current)."""
    state.trials_on_battery += 1
    battery = summary.get('battery_end_v')
    if isinstance(battery, (int, float)) and math.isfinite(battery):
        state.last_battery_v = float(battery)


def progress_text(done: int, total: int, durations_s: list[float]) -> str:
    """``n/N`` and an ETA from the mean duration of the trials run in this session."""
    text = f'{done}/{total}'
    if durations_s and done < total:
        eta = (total - done) * sum(durations_s) / len(durations_s)
        text += f', ETA {int(eta // 60)} min {int(eta % 60):02d} s'
    return text


RunTrial = Callable[[PlannedTrial, Path], dict]


class Campaign:
    """Runs the pending trials of a plan in a directory, resumable at any point.

    ``run_trial(trial, summary_path)`` runs one trial and returns its summary dict (it must
    have written it to ``summary_path``); ``ask(prompt) -> str`` gets the operator's answer
    (``q`` quits); ``say`` prints; ``clock_s`` times the trials for the ETA.
    """

    def __init__(self, plan: CampaignPlan, campaign_dir: Path, run_trial: RunTrial,
                 ask: Callable[[str], str], say: Callable[[str], None],
                 clock_s: Callable[[], float], stop_on_failure: bool = False,
                 max_invalid_reruns: int = MAX_INVALID_RERUNS) -> None:
        self.plan = plan
        self.dir = Path(campaign_dir)
        self.state = load_state(self.dir, plan)
        self._run_trial = run_trial
        self._ask = ask
        self._say = say
        self._clock_s = clock_s
        self._stop_on_failure = stop_on_failure
        self.durations_s: list[float] = []
        self.failures = 0
        if isinstance(max_invalid_reruns, bool) or not isinstance(max_invalid_reruns, int) \
                or not 0 <= max_invalid_reruns <= 100:
            raise CampaignConfigError(
                f'max_invalid_reruns must be 0..100, got {max_invalid_reruns!r}')
        self.max_invalid_reruns = max_invalid_reruns
        self.invalid = 0  # invalid trials this session (each rerun or, past the bound, failed)

    def run(self) -> bool:
        """Run until every trial is finished (True) or the operator quits / a failure stops."""
        trials = plan_trials(self.plan)
        total = len(trials)
        for trial in trials:
            if is_finished(self.dir, trial):
                continue
            reruns = 0
            while True:
                done = sum(is_finished(self.dir, t) for t in trials)
                self._say(f'[{progress_text(done, total, self.durations_s)}] next: '
                          f'{trial.trial_id}')
                steps = manual_steps(trial, self.state, self.plan)
                confirmed = []
                for step in steps:
                    if self._ask(f'{step.text}. Enter when done (q to quit): ').strip() == 'q':
                        save_state(self.dir, self.state)
                        return False
                    confirmed.append(step)
                apply_manual_steps(self.state, trial, confirmed)
                save_state(self.dir, self.state)
                outcome = self._run_one(trial)
                if outcome == 'ok':
                    break
                if outcome == 'invalid' and reruns < self.max_invalid_reruns:
                    reruns += 1
                    self.state.invalid_reruns += 1
                    save_state(self.dir, self.state)
                    self._say(f'trial {trial.trial_id} is invalid: running it again (rerun '
                              f'{reruns} of at most {self.max_invalid_reruns})')
                    continue
                self.failures += 1
                if self._stop_on_failure:
                    return False
        self._say(f'[{total}/{total}] campaign {self.plan.name} complete in {self.dir}'
                  + (f'; {self.state.invalid_reruns} invalid trial(s) run again'
                     if self.state.invalid_reruns else ''))
        return True

    def _run_one(self, trial: PlannedTrial) -> str:
        """Run ``trial``: ``'ok'``, ``'invalid'`` or ``'failed'``; the summary of a trial
        that is not ok is moved out of ``trials/`` (``invalid/`` or ``failed/``)."""
        path = summary_path(self.dir, trial)
        started = self._clock_s()
        summary = self._run_trial(trial, path)
        self.durations_s.append(self._clock_s() - started)
        record_trial(self.state, summary)
        save_state(self.dir, self.state)
        if summary.get('outcome') == 'ok' and is_finished(self.dir, trial):
            return 'ok'
        invalid = summary.get('outcome') == 'invalid'
        if invalid:
            self.invalid += 1
            reasons = summary.get('invalid_reasons') or []
            self._say(f'trial {trial.trial_id} INVALID (not counted): '
                      + '; '.join(str(r) for r in reasons))
        else:
            self._say(f'trial {trial.trial_id} failed at {summary.get("failed_step")}: '
                      f'{summary.get("failure")}')
        if path.exists():
            kept = self.dir / (INVALID_DIR if invalid else FAILED_DIR)
            kept.mkdir(parents=True, exist_ok=True)
            n = len(list(kept.glob(f'{trial.trial_id}.*.json'))) + 1
            os.replace(path, kept / f'{trial.trial_id}.{n}.json')
        return 'invalid' if invalid else 'failed'
