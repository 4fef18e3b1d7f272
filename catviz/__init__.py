"""catviz: replay robot recordings through the CAT traversability pipeline into Rerun."""

import os

# numpy's OpenBLAS runs even a (N, 3) @ (3, 3) product on a thread per core, and its
# threads then busy-wait for the next call: they took the cores from torch and from the
# renderer that ran next (a closed-loop render 49 -> 97 ms; benchmarks/drive_step.py).
# catviz's matrix products are all that small. Set before numpy loads (catviz imports
# it later); a value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
