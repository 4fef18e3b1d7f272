"""catviz: replay robot recordings through the CAT traversability pipeline into Rerun."""

__version__ = "0.1.0"
