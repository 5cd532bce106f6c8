"""The hooks into Brax the baselines need, kept apart so that nothing else patches a library.

- Brax 0.14.2 copies its train state to the devices with ``jax.device_put_replicated``, which
  JAX 0.10 removed. :func:`install` puts flax's replacement in its place where it is missing;
  ``tests/test_brax_env.py`` checks that Brax's PPO trains through it.
- Brax's ``train`` returns its policy only when its step budget is spent, and SAC's gives no
  callback with the parameters. :func:`evaluated_policies` records, while it is active, the
  deterministic policy of every evaluation Brax's ``acting.Evaluator`` runs (PPO, SAC and
  ``experiments.baselines.ddpg`` all evaluate through it), so that a run stopped on a
  wall-clock budget keeps the policy it last evaluated.
"""

from __future__ import annotations

import contextlib

import jax


def install() -> None:
    """Brax 0.14.2 copies its train state to the devices with ``jax.device_put_replicated``,
    which JAX 0.10 removed; where it is missing, give JAX flax's replacement
    (``flax.jax_utils.replicate``: the same arguments, the same stacked, per-device result)."""
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:
        from flax import jax_utils

        jax.device_put_replicated = jax_utils.replicate


@contextlib.contextmanager
def evaluated_policies(store: dict):
    """While active, each ``acting.Evaluator.run_evaluation(params, ...)`` first sets
    ``store["params"]`` to the parameters it evaluates and ``store["policy_fn"]`` to that
    evaluator's ``params -> policy`` (Brax builds it deterministic with
    ``deterministic_eval``)."""
    from brax.training import acting

    init, run = acting.Evaluator.__init__, acting.Evaluator.run_evaluation

    def new_init(self, eval_env, eval_policy_fn, *args, **kwargs):
        self._recorded_policy_fn = eval_policy_fn
        init(self, eval_env, eval_policy_fn, *args, **kwargs)

    def new_run(self, policy_params, *args, **kwargs):
        store["params"], store["policy_fn"] = policy_params, self._recorded_policy_fn
        return run(self, policy_params, *args, **kwargs)

    acting.Evaluator.__init__, acting.Evaluator.run_evaluation = new_init, new_run
    try:
        yield store
    finally:
        acting.Evaluator.__init__, acting.Evaluator.run_evaluation = init, run
