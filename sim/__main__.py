"""``python -m sim``: the command line of the PyBullet world (see :mod:`sim.cli`)."""

from sim.cli import main

raise SystemExit(main())
