"""Chapter 4 studies: robot scouts that align their values with a commander and explain.

One game's round loop (algorithm 1), the synthetic commanders, the analysis of game logs
(figure 4.6, t-tests; the same code reads logs of real people), and the value-alignment study
over the three explanation formats.
"""
