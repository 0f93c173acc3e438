"""Benchmarks that print JSON: ``python -m torchrl_vaenav.bench env``."""
