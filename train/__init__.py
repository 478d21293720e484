"""Training, evaluation and tuning scripts for diffsim (stable-baselines3, Optuna)."""
