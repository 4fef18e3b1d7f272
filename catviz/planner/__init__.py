"""The paper's greedy pure-pursuit planner on one profile's traversability map.

:func:`~catviz.planner.pursuit.plan_on_map` picks the furthest traversable point in view
that the robot can reach from its footprint through traversable pixels, lifts it to the
ground and returns the pure-pursuit arc toward it, with the arc's footprint in the image
and the share of that footprint over pixels the map calls untraversable (the paper's
failure mode: an arc cutting through a correctly masked hazard).
"""
