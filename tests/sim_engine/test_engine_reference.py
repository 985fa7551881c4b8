"""Bit-exact regression: the fixed runs of engine_reference.py give the stored fingerprints.

Exact equality (sha256 of every output array), not a tolerance: the kernels' summation order
is part of the engine's contract (the simulated campaign must give the same numbers to the
digit). A failure lists the arrays that changed; regenerate the store only for an intended
change of the physics (see engine_reference.py).
"""

import json

from engine_reference import STORE, fingerprints, record
import sgi_dem.engine as E


def test_fixed_runs_reproduce_the_stored_fingerprints():
    stored = json.loads(STORE.read_text())
    got = fingerprints(record(E))
    assert sorted(got) == sorted(stored), 'the set of recorded arrays changed'
    changed = [key for key in sorted(stored) if got[key] != stored[key]]
    assert not changed, f'{len(changed)} arrays differ bit-wise, e.g. {changed[:8]}'
