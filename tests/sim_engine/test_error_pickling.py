"""Every typed error of the simulation survives pickling with its fields: trials run in
worker processes (campaigns, the reference ensembles), and an error that cannot be rebuilt
in the parent breaks the whole pool instead of reporting the one trial."""

import pickle

import numpy as np
import pytest
from sgi_dem.engine import errors as engine_errors
from sgi_dem.ladder import LadderError
from sgi_dem.rom import layout as L
from sgi_dem.rom.model import RomConfigError, RomRangeError, RomStepError

GUARDS = [cls for cls in vars(engine_errors).values()
          if isinstance(cls, type) and issubclass(cls, engine_errors.GuardError)]


@pytest.mark.parametrize('cls', GUARDS, ids=lambda c: c.__name__)
def test_guard_errors_round_trip_with_their_fields(cls):
    error = cls('overlap 0.3 of the radius', step=1234, time_s=0.0026, grain=17,
                position=(0.1, -0.02), value=0.3)
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is cls and str(back) == str(error)
    assert (back.step, back.time_s, back.grain, back.position, back.value) == (
        1234, 0.0026, 17, (0.1, -0.02), 0.3)


def test_rom_and_ladder_errors_round_trip_with_their_fields():
    for error in (RomConfigError('dt_s', 1.0, 'outside [1e-6, 1e-2] s'),
                  LadderError('side_wall', True, 'no rung was measured with a side wall'),
                  RomRangeError('the disk reached the floor')):
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is type(error) and str(back) == str(error)
    state = np.zeros(L.S_SIZE)
    state[L.S_T] = 0.25
    back = pickle.loads(pickle.dumps(RomStepError(L.ST_SINGULAR, 250, state)))
    assert (back.status, back.steps_done, back.state[L.S_T]) == (L.ST_SINGULAR, 250, 0.25)
