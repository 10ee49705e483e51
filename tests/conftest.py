"""Test settings: CPU JAX, one torch thread (small nets are 3-9x faster so on 2 cores).

The test session is an entry point: thread counts are set here, not in library code.
"""

import os
import warnings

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
