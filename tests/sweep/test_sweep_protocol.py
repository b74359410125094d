"""Both study kinds implement the one `Study` protocol, with its signatures; per-scenario seeds by hand."""

import inspect

import numpy as np

from etasmc_sitl.sweep.numerical import NumericalStudy
from etasmc_sitl.sweep.protocol import Study, scenario_seed
from etasmc_sitl.sweep.sitl import SitlStudy

METHODS = ("fingerprint", "base_record", "varied", "draw", "plan", "run", "default_workers")


def test_both_kinds_are_studies(tiny_study, two_flights):
    for study, kind, mode in ((tiny_study[0], NumericalStudy, "numerical"), (two_flights[0], SitlStudy, "sitl")):
        assert isinstance(study, Study) and type(study) is kind and study.mode == mode
        assert isinstance(study.name, str) and isinstance(study.scenarios, int) and isinstance(study.seed, int)
        assert study.algorithms == ["proposed", "alg37"]
    assert (NumericalStudy.retryable, SitlStudy.retryable) == (False, True)


def test_the_kinds_methods_take_the_protocols_parameters():
    for name in METHODS:
        want = list(inspect.signature(getattr(Study, name)).parameters)
        for kind in (NumericalStudy, SitlStudy):
            got = list(inspect.signature(getattr(kind, name)).parameters)
            assert got[:len(want)] == want, f"{kind.__name__}.{name}{got} vs Study.{name}{want}"
            extra = list(inspect.signature(getattr(kind, name)).parameters.values())[len(want):]
            assert all(p.kind is p.KEYWORD_ONLY and p.default is not p.empty for p in extra), (kind, name, extra)


def test_scenario_seeds_by_hand():
    hi, lo = np.random.SeedSequence([7, 3]).generate_state(2, np.uint32)
    assert scenario_seed(7, 3) == ((int(hi) << 32) | int(lo)) & (2 ** 63 - 1)
    seeds = [scenario_seed(7, i) for i in range(1000)]
    assert len(set(seeds)) == 1000 and all(0 <= s < 2 ** 63 for s in seeds)
    assert scenario_seed(7, 3) != scenario_seed(8, 3)
