"""Hypothesis settings of the property tests: derandomized (the same examples on every run and
machine, no example database), no per-example deadline (a mesh takes what it takes), and a
bounded number of examples so that this folder runs in about two minutes on two cores."""
from hypothesis import HealthCheck, settings

settings.register_profile(
    "guarantees", derandomize=True, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile("guarantees")

# Hypothesis also draws floats and integers found in the source of the local modules imported so
# far (providers._get_local_constants), so the examples depended on which other tests had run in
# the same process: the whole suite and this folder alone meshed different inputs. The pool is
# pinned empty, so that the examples depend on the strategies and the seed alone.
from hypothesis.internal.conjecture import providers  # noqa: E402

_NO_LOCAL_CONSTANTS = providers.Constants()
providers._get_local_constants = lambda: _NO_LOCAL_CONSTANTS
