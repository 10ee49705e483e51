"""Test settings: CPU JAX, one torch thread (small nets are 3-9x faster so on 2 cores).

The test session is an entry point: thread counts are set here, not in library code.
"""

import os
import warnings

import pytest

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by spawned study workers
os.environ.setdefault("MPLBACKEND", "Agg")
warnings.filterwarnings("ignore", category=FutureWarning, module="arviz")

try:
    import torch
except ImportError:  # torch is a runtime dependency; tolerate its absence only here
    torch = None
else:
    torch.set_num_threads(1)


@pytest.fixture
def howwhy(capsys):
    """`howwhy ARGV` in this process: ``howwhy(*argv) -> (exit code, stdout, stderr stripped)``."""
    from howwhy.studies.cli.main import main

    def run(*argv):
        try:
            code = main(list(argv))
        except SystemExit as stop:
            code = stop.code
        captured = capsys.readouterr()
        return code, captured.out, captured.err.strip()

    return run
