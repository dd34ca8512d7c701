"""Learning: the TransRL algorithm, its teacher, and the PPO / SAC baselines (SB3)."""
