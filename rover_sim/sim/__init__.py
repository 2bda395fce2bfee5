"""The simulation: everything that drives MuJoCo, rendering aside.

`scene` builds the MuJoCo model of a terrain and a rover; `rover` holds the rover
presets and their MJCF; `controller` is the waypoint follower (pure functions over
floats); `physics` is the `Mover` that drives each leg and reports where it stopped.
A new rover preset goes in `rover` and is registered in `rover_sim.registry`.
"""
