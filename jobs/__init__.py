"""The job layer that the API (``service``) and the workers (``worker``) share: the defaults
(``defaults``), the one settings model (``settings``), job storage (``storage``), job records in
Redis (``records``), the RQ queue and the one Redis client factory (``queue``), job metrics
(``metrics``) and the reaper of jobs whose worker vanished (``reaper``).

It imports neither ``service`` nor ``worker``, and never the C++ core (docs/architecture.md).
"""
