"""catviz: replay robot recordings through the CAT traversability pipeline into Rerun."""

from catviz.core.threads import configure_environment, keep_freed_memory

# OpenMP's wait policy and OpenBLAS's thread count are read when those libraries load:
# set them before numpy, torch or numba do (catviz.core.threads says what each one costs).
configure_environment()
# Freed tensors' memory stays for the next frame's instead of being faulted in afresh.
keep_freed_memory()

__version__ = "0.1.0"
