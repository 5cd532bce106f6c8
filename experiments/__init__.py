"""Experiment scripts on top of ``bgcb_jax``: sweeps, time to accuracy, benchmarks, figures.

Each is a module run from the repository root, ``python -m experiments.NAME --help``; what
they share is :mod:`experiments.common`. The package ``bgcb_jax`` never imports from here.
"""
