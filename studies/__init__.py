"""Reproduced experiments, the `howwhy` command line and the run folder / HTML report."""
