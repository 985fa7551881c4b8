"""Bags made by the project's own trials, once per session, for the analysis tests.

Each trial is the README's simulated trial (``python -m sgi_sim.graph_trial``): sim_node with
the scripted plant (the intruder emulator's passive profile, sgi_bridge's ScriptedRotation:
40 deg, ground-truth ``sim/pose``), controller_node, recorder_node and the ``trial`` runner,
each its own process on sim time. Two trials run at a time, each pair on its own DDS domain
(the session's, and one from 201..231, outside the 1..200 the test sessions use), so the
session costs about two trial durations. ``SGI_ANALYSIS_BAGS=<dir>`` reuses the campaign of an
earlier session (its ``analysis_campaign0`` directory) while developing the analysis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest

TRIALS = (('off', 0), ('threshold', 0), ('off', 1), ('threshold', 1))
OMEGA_START_DPS = 70.0
TRIAL_TIMEOUT_S = 150.0


@dataclass
class AnalysisBags:
    """The campaign folder and the bag of each (mode, seed)."""

    root: Path
    bags: dict[tuple[str, int], Path]
    _loaded: dict = field(default_factory=dict)

    def bag(self, mode: str, seed: int = 0) -> Path:
        return self.bags[(mode, seed)]

    def loaded(self, mode: str, seed: int = 0):
        """(TrialBag, TrialResult) of a bag, read and analysed once per session."""
        from sgi_analysis.bag_io import load_trial
        from sgi_analysis.metrics import analyze_trial

        key = (mode, seed)
        if key not in self._loaded:
            trial = load_trial(self.bags[key])
            self._loaded[key] = (trial, analyze_trial(trial))
        return self._loaded[key]


def _start(out: Path, mode: str, seed: int, domain: str) -> tuple[subprocess.Popen, Path]:
    out.mkdir(parents=True)
    log = out / 'graph_trial.log'
    env = dict(os.environ, ROS_DOMAIN_ID=domain, PYTHONUNBUFFERED='1')
    with open(log, 'wb') as stream:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'sgi_sim.graph_trial', '--plant', 'scripted', '--mode',
             mode, '--omega-start-dps', str(OMEGA_START_DPS), '--seed', str(seed),
             '--output-dir', str(out), '--timeout-s', str(TRIAL_TIMEOUT_S - 10)],
            stdout=stream, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
    return proc, log


def _finish(proc: subprocess.Popen, log: Path) -> None:
    try:
        code = proc.wait(timeout=TRIAL_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        # SIGINT: graph_trial ends its own children (by pid) in its finally block.
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        code = None
    assert code == 0, f'graph_trial exited {code}:\n{log.read_text(errors="replace")[-4000:]}'


@pytest.fixture(scope='session')
def analysis_bags(tmp_path_factory) -> AnalysisBags:
    reuse = os.environ.get('SGI_ANALYSIS_BAGS')
    if reuse:
        found = {key: sorted((Path(reuse) / f'{key[0]}_{key[1]}' / 'bags').glob(
            '*/metadata.yaml')) for key in TRIALS}
        assert all(len(v) == 1 for v in found.values()), f'{reuse}: not a campaign: {found}'
        return AnalysisBags(Path(reuse), {k: v[0].parent for k, v in found.items()})
    root = tmp_path_factory.mktemp('analysis_campaign')
    domains = (os.environ['ROS_DOMAIN_ID'], str(201 + os.getpid() % 31))
    bags: dict[tuple[str, int], Path] = {}
    for pair_start in range(0, len(TRIALS), 2):
        running = []
        try:
            for (mode, seed), domain in zip(TRIALS[pair_start:pair_start + 2], domains,
                                            strict=True):
                out = root / f'{mode}_{seed}'
                running.append(((mode, seed), out, *_start(out, mode, seed, domain)))
        finally:
            failures = []
            for key, out, proc, log in running:  # wait for every one before failing
                try:
                    _finish(proc, log)
                except AssertionError as failure:
                    failures.append(str(failure))
                    continue
                found = sorted((out / 'bags').glob('*/metadata.yaml'))
                if len(found) != 1:
                    failures.append(f'{out}: {len(found)} bags')
                else:
                    bags[key] = found[0].parent
            assert not failures, '\n'.join(failures)
    return AnalysisBags(root, bags)
