"""compile_kernels (run by scripts/setup_env.sh) goes through the engine's kernels: after it,
the dispatchers a trial calls hold compiled code, and a second call only loads it."""

from sgi_dem.engine import kernels
from sgi_dem.engine.compile import compile_kernels


def test_compile_kernels_compiles_what_a_trial_runs():
    first = compile_kernels()
    again = compile_kernels()
    assert first > 0.0 and again > 0.0
    for dispatcher in (kernels.run_steps, kernels.compute_forces, kernels.build_pairs,
                       kernels.build_near, kernels.build_near_walls, kernels.total_energy):
        assert dispatcher.signatures, f'{dispatcher.__name__} was not compiled'
