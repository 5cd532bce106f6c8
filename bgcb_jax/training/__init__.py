"""The training system: train state, learner chunk, sharding, checkpoints, runner, evaluation."""
