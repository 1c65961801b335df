"""Rollouts: the batched lockstep episode runner and the agents that act in it.

Used by training (RL fine-tuning) and evaluation (the paper's table) alike: both describe work
as :class:`HouseJob` s and run them in :class:`RolloutWorker` s (one per process).
"""
