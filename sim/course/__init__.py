"""The teaching wing: what the lesson notebooks need and the algorithms do not.

- :mod:`sim.course.checks`: the self-checks of each lesson and their machinery.
- :mod:`sim.course.notebook`: notebook plumbing (demo cells, the grading switch).
- :mod:`sim.course.lesson_code`: loading a student's functions from an earlier lesson's notebook.
- :mod:`sim.course.lesson1_plots`, :mod:`sim.course.association_plots`, :mod:`sim.course.tree_plots`: lesson-specific pictures.
- :mod:`sim.course.detection_plots`: lesson 4's pictures (a scan, its segments, circle fits, detections).
- :mod:`sim.course.figure_checks`: whether a drawn figure makes its point (legends off the data, ellipses inside, labels).
- :mod:`sim.course.export`: a notebook as one offline HTML page (``fastslam export-html``).
- :mod:`sim.course.mathsvg`: LaTeX equations to inline SVG, offline (slides, feedback pages).

It imports :mod:`sim`; nothing else in :mod:`sim` imports it.
"""
