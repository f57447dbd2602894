"""Design time (gamma0, delta_c, T_f, run table) for n = 4, 16, 64, and `ptstab reproduce` wall time.

Run: .venv/bin/python bench/bench_design.py  (medians of 3; reproduce: one run, 4 cases)
"""
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import ptstab_ros  # noqa: F401  (first: single-threaded BLAS before numpy loads)
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from systems import chain_blocks  # noqa: E402

from ptstab_ros.core import design as design_mod  # noqa: E402
from ptstab_ros.core.design import Ball, design  # noqa: E402


def main():
    print("| n | m | NestedPLE set-up [s] | gamma0 [s] | delta_c [s] | T_f [s] | run table [s] | total [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for n, reps in ((4, 3), (16, 3), (64, 1)):
        A, B = chain_blocks(n)
        rows = []
        for _ in range(reps):
            design_mod._DELTA_C_CACHE.clear()   # time delta_c every time
            d = design(A=A, B=B, omega=Ball(1.0))
            rows.append([d.timings[k] for k in ("ple", "gamma0", "delta_c", "T_f", "run_table", "total")])
        med = np.median(np.array(rows), axis=0)
        print(f"| {n} | {d.m} | " + " | ".join(f"{v:.2f}" for v in med) + " |")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ptstab_ros.cli", "reproduce", "--out", tmp, "--json"],
                       check=True, capture_output=True)
        wall = time.perf_counter() - t0
    print()
    print("| command | wall time [s] | target [s] |")
    print("|---|---|---|")
    print(f"| ptstab reproduce (D = 1..4: designs, continuous-time runs of both laws, 3 figures) | {wall:.1f} | 20 |")


if __name__ == "__main__":
    main()
