"""The FastSLAM course kit's world: everything a student may import.

- :mod:`sim.geometry`: poses, odometry increments, range-bearing geometry, angle wrapping.
- :mod:`sim.log`: the log format every data source produces and every filter consumes.
- :mod:`sim.world`, :mod:`sim.sensors`, :mod:`sim.scenario`, :mod:`sim.record`: the PyBullet world.
- :mod:`sim.datasets`: loaders of the public data sets into logs.
- :mod:`sim.metrics`, :mod:`sim.plotting`: scoring and drawing estimates.

``sim`` never imports the reference solutions or the autograder.
"""

__version__ = "0.1.0"
