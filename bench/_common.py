"""Shared set-up of the benchmarks: one BLAS thread (set before numpy is imported: import this
module first), the repository on sys.path, and a best-of-N timer."""

import os
import sys
import time
from pathlib import Path

for _var in (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
):
    os.environ[_var] = "1"

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def best_time(fn, repeats: int) -> float:
    """The shortest of ``repeats`` timed calls of ``fn`` [s] (the VM's timer noise is large)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
