"""Host loops: one run (chunks, stop criteria, checkpoints, zeta0), ensembles and the worker
pool, checkpoints, gradients of Fmax, the run-time estimate of ``jaxcrush info``."""
