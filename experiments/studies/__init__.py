"""Studies of the trainer: seed and variant sweeps, noise robustness, failure modes."""
