"""Drivers that connect the models to data and to the sims (parsers, samplers, planners)."""
