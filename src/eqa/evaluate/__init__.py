"""Evaluation: metrics, episode runner, tables, oracles and baselines."""
