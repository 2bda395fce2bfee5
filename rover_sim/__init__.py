"""rover-sim: a physics-backed simulator for planetary rovers that explore with active learning.

Only this package imports MuJoCo; `terrains`, `models` and `strategies` stay plain.
"""
