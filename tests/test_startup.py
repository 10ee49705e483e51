"""`howwhy --help` and every `howwhy SUB --help` load none of the heavy libraries.

main.py imports every subcommand module to list them, and configures the one named, so a heavy
import at the top of a CLI module (or of what its ``configure`` reads) would land on each help.
One subprocess builds the parser as each help does and names what each step loaded.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

# each costs 0.1-2 s to import (numpy only on the top-level help, which lists subcommands)
HEAVY = (
    "torch",
    "jax",
    "numpyro",
    "scipy.stats",
    "matplotlib.pyplot",
    "stable_baselines3",
    "arviz",
    "numba",
    "pybullet",
)

PROBE = """
import json, sys
from howwhy.studies.cli.main import SUBCOMMANDS, build_parser

heavy = json.loads(sys.argv[1])
loaded = {}
build_parser([])  # `howwhy --help`
loaded["howwhy --help"] = [m for m in (*heavy, "numpy") if m in sys.modules]
for name in SUBCOMMANDS:  # `howwhy NAME --help` (and its subcommands' helps: one parser)
    build_parser([name])
    loaded[f"howwhy {name} --help"] = [m for m in heavy if m in sys.modules]
print(json.dumps(loaded))
"""


def test_help_loads_no_heavy_library():
    found = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    loaded = json.loads(found.stdout)
    assert set(loaded) >= {"howwhy --help", "howwhy bottle --help", "howwhy rl --help"}
    assert {help_: modules for help_, modules in loaded.items() if modules} == {}
