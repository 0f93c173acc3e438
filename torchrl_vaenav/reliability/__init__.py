"""Reliability runs: kill -9 trials with resume, a memory soak, a killed ParallelEnv worker.

``python -m torchrl_vaenav.reliability {kill,soak,parallel}``; docs/reliability.md lists the figures.
"""
