"""The BG–CB learner: networks, losses, entropy schedule, DAER replay and one update."""
