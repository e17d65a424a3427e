"""The FastSLAM course kit's world: everything a student may import.

- :mod:`sim.geometry`: poses, odometry increments, range-bearing geometry, angle wrapping.
- :mod:`sim.log`: the log format every data source produces and every filter consumes.
- :mod:`sim.world`, :mod:`sim.sensors`, :mod:`sim.scenario`, :mod:`sim.record`: the PyBullet world.
- :mod:`sim.datasets`: loaders of the public data sets into logs.
- :mod:`sim.metrics`, :mod:`sim.plotting`, :mod:`sim.animation`: scoring and drawing estimates.
- :mod:`sim.synthetic`: small exact-noise logs without physics; :mod:`sim.treemaps`: the node
  store of the tree maps.
- :mod:`sim.course`: the teaching wing (self-checks, notebook plumbing, lesson plots). It
  imports the rest of ``sim``; the rest of ``sim`` never imports it.

``sim`` never imports the reference solutions or the autograder.
"""

__version__ = "0.1.0"
