"""bccmesh workers: RQ workers (fork-per-job work horses) that run the mesher on queued jobs."""
