"""Experiments on top of ``bgcb_jax``, one module run from the repository root each
(``python -m experiments.GROUP.NAME --help``):

- ``bench``: speed and memory benchmarks (``bench_*``), each with its baseline in the same run;
- ``baselines``: DDPG, Brax PPO/SAC and SB3 SAC against BG–CB on the same task and pairs;
- ``studies``: seed × variant sweeps, noise robustness, failure modes;
- ``figures``: the paper's figures and the curves, drawn from ``experiments/results/``;
- ``tools``: the arm's muscle length ranges, a runner for a remote GPU.

A script imports the package, :mod:`experiments.common` and modules of its own group. The
package ``bgcb_jax`` never imports from here.
"""
