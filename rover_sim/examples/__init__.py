"""Runnable examples that come with the installed package: ``python -m
rover_sim.examples.env_rollout`` (a random policy and the paper's learner through the
Gymnasium environment) and ``python -m rover_sim.examples.train_ppo`` (MaskablePPO trained
on the random-field family and tested on held-out fields). Both need the ``rl`` extra."""
