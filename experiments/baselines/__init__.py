"""The paper's comparisons: Brax PPO and SAC, DDPG and SB3 SAC on the same task and pairs."""
