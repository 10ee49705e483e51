"""Experiments and the programs around them (the top of the dependency direction).

``run/`` is the machinery every study shares: the registry, the run folder and its context (the
one seed rule), the executor (local pool or Ray), the driver, the report and atomic writes.
``cli/`` is the `howwhy` command (parsing and printing only). ``bottle/``, ``openlock/`` and
``scout/`` hold the science of chapters 2, 3 and 4, one folder per system, named like the sims;
they import run/, inference/, models/ and sims/, never each other.
"""
