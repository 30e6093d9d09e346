"""SeqAdjust adjustment engine: pure numpy/scipy/pyproj, no QGIS.

Data flows one way: tables -> :class:`problem.BlockProblem` -> :func:`solver.adjust`
-> :class:`results.BlockResult`. Angles are radians inside the engine; units are
converted at the edges (the QGIS algorithms and the table readers).
"""
