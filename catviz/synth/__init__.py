"""catworld: procedural RGB-D recordings with exact per-embodiment ground truth.

No real robot data can be downloaded here, so catviz renders its own: small outdoor
scenes (:mod:`~catviz.synth.scenes`), ray-cast per pixel (:mod:`~catviz.synth.renderer`)
through realistic sensor models (:mod:`~catviz.synth.sensor`) along per-robot routes
(:mod:`~catviz.synth.trajectories`) with timed events (:mod:`~catviz.synth.events`), with
ground truth per profile (:mod:`~catviz.synth.groundtruth`), written as ROS 2 mcap bags
(:mod:`~catviz.synth.recorder`). ``catviz synth`` is :func:`catviz.synth.batch.render_batch`.

Which runs are bundled and how the seed splits are named is the dataset catalogue,
:mod:`catviz.catalog`; this module holds only catworld's render defaults, so importing
it stays cheap.
"""

from __future__ import annotations

DEFAULT_SEED = 7
DEFAULT_DURATION_S = 12.0
DEFAULT_RATE_HZ = 10.0
