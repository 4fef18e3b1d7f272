"""Test-wide settings.

HF_HUB_OFFLINE=1: no weights can be downloaded here; a hub id then fails in ~2 s
instead of ~25 s of retries. Set before anything imports huggingface_hub.
"""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
