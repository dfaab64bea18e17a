"""Viewpoint selection (paper §4.1-4.4): the problem, its solvers and the final ranking, one home per equation.

| module | what |
|---|---|
| ``bits`` | bit-packed masks and the one popcount every coverage and visibility count uses |
| ``coverage`` | Eq. 2 (in view), Eq. 3 for one view (C(v)), Eq. 8 and Eq. 9 per camera, G(s, obj) of Eq. 12 |
| ``problem`` | ``ViewSelectionProblem``: C(V) (Eq. 3) and d(V) of combinations, -AvgVis (Eq. 4) as an objective |
| ``pareto`` | non-dominated sorting, the hypervolume and its reference point |
| ``solvers`` | ``solve_exact`` (every combination) and ``solve_nsga2`` (the paper's NSGA-II, pymoo) |
| ``ranking`` | §4.4.2: the Pareto solutions ranked by AvgVis (place) or coverage (pick) |

The visibility model (Eq. 5-7) is ``viewsel.visibility.model``; the ray casters are in ``viewsel.visibility``.
pymoo is imported by ``problem`` and ``solvers`` only, so ``bits``, ``coverage``, ``pareto`` and ``ranking``
stay light.
"""
