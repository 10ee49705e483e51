"""Generative models of the three systems, declared in numpyro (torch for the haptic nets)."""
