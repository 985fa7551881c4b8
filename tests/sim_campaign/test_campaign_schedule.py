"""sim_campaign's scheduling and ETA without processes: trials and pours replaced by fakes,
the wall clock injected.

The ETA must fall while trials run (it grew by a minute every 30 s: it divided the session's
elapsed time by the trials finished), and beds pour in parallel with the trials of the beds
already ready.
"""

from __future__ import annotations

from pathlib import Path
import threading

from fixtures.processes import wait_until
import pytest
from sgi_release.campaign import plan_trials
from sgi_sim import sim_campaign
from sgi_sim.sim_campaign import (
    BedJob,
    CampaignRun,
    SessionEta,
    _Running,
    eta_text,
    list_schedule,
    load_sim_campaign,
)

HERE = Path(__file__).resolve().parent
TINY = HERE / 'tiny_scripted.yaml'


def test_list_schedule_fills_the_first_free_slot_and_waits_for_a_bed():
    # Two slots, one busy for 10 s more: jobs of 30 s go to the idle slot, then the other.
    ends, last = list_schedule([10.0], [(30.0, 0.0), (30.0, 0.0), (30.0, 0.0)], 2)
    assert ends == [30.0, 40.0, 60.0] and last == 70.0 - 10.0
    # A job whose bed is ready only at 50 s starts then, even on an idle slot.
    assert list_schedule([], [(30.0, 50.0)], 2) == ([80.0], 80.0)
    assert list_schedule([5.0, 7.0], [], 2) == ([], 7.0)


def test_no_eta_before_the_first_trial_then_one_from_the_measured_trials():
    eta = SessionEta(slots=2)
    assert eta.estimate_s([10.0, 10.0], [None] * 4, {}, []) is None
    assert eta_text(0, 6, None) == '0/6, ETA after the first trial'
    eta.trial_s.append(100.0)
    # 1 running (40 s in, 60 s left) + 3 waiting of 100 s on 2 slots: 0-100 | 60-160, 160-260?
    # slot A frees at 60: job 1 60-160; slot B idle: job 2 0-100, job 3 100-200 -> 200 s.
    assert eta.estimate_s([40.0], [None] * 3, {}, []) == pytest.approx(200.0)
    assert eta_text(3, 6, 200.0) == '3/6, ETA 3 min 20 s'
    assert eta_text(6, 6, None) == '6/6'


def test_the_eta_falls_while_trials_run_and_never_grows_for_an_overrunning_trial():
    eta = SessionEta(slots=2, trial_s=[200.0])
    seen = [eta.estimate_s([e, e + 50.0], [None] * 3, {}, []) for e in range(0, 400, 30)]
    assert all(b <= a for a, b in zip(seen, seen[1:], strict=False)), seen
    assert seen[1] == pytest.approx(seen[0] - 30.0)  # 30 s later: 30 s less
    assert seen[-1] == pytest.approx(400.0)  # both overran: the 3 waiting ones on 2 slots


def test_pours_are_in_the_eta_and_a_trial_waits_for_its_own_bed():
    eta = SessionEta(slots=2, trial_s=[100.0])
    # Bed 2 has 50 s left, bed 3 not started; one trial on a ready bed, one each on 2 and 3.
    left = eta.estimate_s([], [None, (2, False), (3, False)],
                          {(2, False): (30.0, 50.0)}, [(3, False)])
    # bed 3 starts on the idle slot: 0-80 (mean pour = 30 + 50 s); the ready trial at 50 s
    # (bed 2's slot) -> 150; bed 2's trial at 80 -> 180; bed 3's trial at 150 -> 250.
    assert left == pytest.approx(250.0)
    # A pour without its own estimate yet: no ETA (rather than a guess).
    assert eta.estimate_s([], [None], {(2, False): (5.0, None)}, []) is None


class _Clock:
    """A wall clock that moves only when the test says so."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def _fake_trials(run: CampaignRun, clock: _Clock, release: dict[str, threading.Event],
                 started: list[str]):
    def fake_run_trial(trial, _domain):
        record = _Running(trial, clock())
        with run._lock:
            run.running[trial.trial_id] = record
        started.append(trial.trial_id)
        release[trial.trial_id].wait(60)
        with run._lock:
            del run.running[trial.trial_id]
        return {'outcome': 'ok', 'rotation_deg': 1.0,
                'sim_campaign': {'wall_s': round(clock() - record.started, 1)}}
    return fake_run_trial


def _etas(lines: list[str]) -> list[float]:
    out = []
    for line in lines:
        if 'running:' in line and 'ETA ' in line and 'ETA after' not in line:
            text = line.split('ETA ', 1)[1].split(']', 1)[0]
            minutes, rest = text.split(' min ')
            out.append(60.0 * int(minutes) + int(rest.split(' s')[0]))
    return out


def test_heartbeat_eta_falls_as_the_clock_moves_with_no_trial_finishing(tmp_path, monkeypatch):
    """Fails with the previous rule (session elapsed / trials finished x trials left)."""
    monkeypatch.setattr(sim_campaign, 'HEARTBEAT_S', 0.02)
    campaign = load_sim_campaign(TINY)
    trials = plan_trials(campaign.plan)
    clock = _Clock()
    said: list[str] = []
    run = CampaignRun(campaign, tmp_path / 'out', jobs=1, say=said.append, clock=clock)
    release = {t.trial_id: threading.Event() for t in trials}
    started: list[str] = []
    run.run_trial = _fake_trials(run, clock, release, started)
    worker = threading.Thread(target=run.run, args=(trials, 3, 0), daemon=True)
    worker.start()
    try:
        assert wait_until(lambda: len(started) == 1, 10)
        clock.now += 120.0
        release[trials[0].trial_id].set()  # the first trial took 120 s
        assert wait_until(lambda: len(started) == 2, 10)
        assert any('1/3, ETA 4 min 00 s' in s for s in said), said
        # 4 x 30 s more with the second trial running: 30 s less each time (the previous
        # rule said 240 s more and then 270, 300, ... s).
        for expected in (210.0, 180.0, 150.0, 120.0):
            clock.now += 30.0
            assert wait_until(lambda e=expected: e in _etas(said), 10), said
        etas = _etas(said)
        assert all(b <= a for a, b in zip(etas, etas[1:], strict=False)), said
        clock.now += 300.0  # the trial overruns the mean: the ETA stays, it does not grow
        assert wait_until(lambda: _etas(said)[-1] == 120.0 and len(_etas(said)) > len(etas),
                          10), said
    finally:
        for event in release.values():
            event.set()
        worker.join(30)
    assert not worker.is_alive()


def test_beds_pour_in_parallel_and_a_trial_starts_on_the_first_ready_bed(tmp_path):
    """Two slots, two beds to pour: both pour at once; bed 0's trials start while bed 1
    still pours; a bed that fails fails its trials (and no trial runs on it)."""
    path = tmp_path / 'c.yaml'
    path.write_text("repetitions: 3\nconditions: [{ballast_units: 2, mode: 'off'}]\n"
                    'sim: {plant: dem, bed_seeds: [0, 1, 2]}\n')
    campaign = load_sim_campaign(path)
    trials = plan_trials(campaign.plan)
    clock = _Clock()
    said: list[str] = []
    run = CampaignRun(campaign, tmp_path / 'out', jobs=2, say=said.append, clock=clock)
    release = {t.trial_id: threading.Event() for t in trials}
    started: list[str] = []
    run.run_trial = _fake_trials(run, clock, release, started)
    pours = {0: threading.Event(), 1: threading.Event()}
    pouring: list[int] = []

    def fake_pour(job: BedJob, events) -> None:
        pouring.append(job.seed)
        pours[job.seed].wait(60)
        if job.seed == 1:
            job.failure = 'prepare_bed exit code 2: bad scene'
            events.put(('bed', job, None))
        else:
            events.put(('bed', job, {'seed': 0, 'n_grains': 3000, 'phi_2d': 0.83,
                                     'prep_sim_s': 1.2, 'path': 'bed0.npz'}))

    run.pour_bed = fake_pour
    beds = [BedJob(0), BedJob(1), BedJob(2, state='ready')]
    result: list[bool] = []
    worker = threading.Thread(target=lambda: result.append(run.run(trials, 3, 0, beds)),
                              daemon=True)
    worker.start()
    try:
        # Both slots pour (bed 2 is cached, but pours come first: they unblock trials).
        assert wait_until(lambda: sorted(pouring) == [0, 1], 10), said
        assert started == []
        clock.now += 100.0
        pours[0].set()
        # Bed 0 ready: its slot goes to a trial (bed 2's or bed 0's) while bed 1 pours.
        assert wait_until(lambda: len(started) == 1, 10), said
        assert beds[1].state == 'pouring'
        assert any('bed seed 0: ready, 3000 grains' in s and 'poured in 100 s' in s
                   for s in said), said
        pours[1].set()
        assert wait_until(lambda: any('could not be poured' in s for s in said), 10), said
        for event in release.values():
            event.set()
        worker.join(30)
    finally:
        for event in (*release.values(), *pours.values()):
            event.set()
    assert result == [False]
    rep_of_seed1 = next(t for t in trials if t.repetition == 2).trial_id
    assert run.failed == [rep_of_seed1] and rep_of_seed1 not in started
    assert sorted(started) == sorted(t.trial_id for t in trials if t.repetition != 2)
    assert any('bed seed 1: FAILED: prepare_bed exit code 2: bad scene' in s for s in said)


@pytest.mark.graph
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_real_pour_reports_its_progress_as_it_comes_then_the_bed(tmp_path, monkeypatch):
    """pour_bed runs the real prepare_bed process (a tiny scene, ~1 s of physics): its
    progress lines arrive while it pours, then the bed's record; the bed is in the cache."""
    import queue

    import yaml

    monkeypatch.setenv('SGI_CACHE_DIR', str(tmp_path / 'cache'))
    monkeypatch.setattr(sim_campaign, 'POUR_PROGRESS_S', 0.001)
    scene = tmp_path / 'scene.yaml'
    scene.write_text(yaml.safe_dump({'scene': {
        'region_width_m': 0.10, 'region_fill_height_m': 0.03, 'grain_radius_min_m': 0.002,
        'intruder': {'radius_m': 0.02, 'ballast_pos_body_m': [-0.012, 0.0]},
        'pour': {'n_batches': 2, 'batch_settle_max_s': 0.1, 'relax_max_s': 0.05}}}))
    path = tmp_path / 'c.yaml'
    path.write_text("repetitions: 1\nconditions: [{ballast_units: 2, mode: 'off'}]\n"
                    f'sim: {{plant: dem, bed_seeds: [3], scene_file: {scene}}}\n')
    campaign = load_sim_campaign(path)
    run = CampaignRun(campaign, tmp_path / 'out', jobs=1)
    [job] = sim_campaign.bed_jobs(campaign, plan_trials(campaign.plan))
    assert job.state == 'queued'
    events: queue.SimpleQueue = queue.SimpleQueue()
    run.pour_bed(job, events)
    got = []
    while not events.empty():
        got.append(events.get())
    kinds = [e[0] for e in got]
    assert kinds[-1] == 'bed' and kinds.count('bed') == 1 and 'progress' in kinds, got
    record = got[-1][2]
    assert record is not None and record['seed'] == 3 and not record['from_cache']
    assert Path(record['path']).is_file()
    assert [p.phase_index for _k, _j, p in got[:-1]] == sorted(p.phase_index
                                                              for _k, _j, p in got[:-1])
    # Now cached: the next session finds it ready without a process.
    [again] = sim_campaign.bed_jobs(campaign, plan_trials(campaign.plan))
    assert again.state == 'ready'
