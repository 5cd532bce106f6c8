"""Self-check: ``python -m bgcb_jax.env`` loads the arm, checks P0, runs a batched rollout."""

from bgcb_jax.env.selfcheck import main

main()
