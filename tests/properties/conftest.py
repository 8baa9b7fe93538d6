"""Hypothesis settings of the property tests: derandomized (the same examples on every run and
machine, no example database), no per-example deadline (a mesh takes what it takes), and a
bounded number of examples so that this folder runs in about two minutes on two cores."""
from hypothesis import HealthCheck, settings

settings.register_profile(
    "guarantees", derandomize=True, database=None, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile("guarantees")
