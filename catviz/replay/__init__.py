"""``catviz replay``: a recording streamed through the pipeline into Rerun.

- :mod:`~catviz.replay.sink`: where the stream goes (save / spawn / connect / serve);
- :mod:`~catviz.replay.views`: the optional model, labels, metrics and plan views;
- :mod:`~catviz.replay.run`: the loop, :func:`run_replay`;
- :mod:`~catviz.replay.session`: the command as a request,
  :func:`~catviz.replay.session.replay_session`;
- :mod:`~catviz.replay.info`: ``catviz info``'s table.
"""

from catviz.replay.run import ReplayResult, run_replay
from catviz.replay.sink import (
    SERVE_GRPC_PORT,
    SERVE_WEB_PORT,
    Sink,
    default_sink,
    has_display,
    keep_serving,
)
from catviz.replay.views import (
    LabelsView,
    MetricsView,
    ModelOptions,
    PlanView,
    load_model,
    replay_checkpoint,
)

__all__ = [
    "SERVE_GRPC_PORT",
    "SERVE_WEB_PORT",
    "LabelsView",
    "MetricsView",
    "ModelOptions",
    "PlanView",
    "ReplayResult",
    "Sink",
    "default_sink",
    "has_display",
    "keep_serving",
    "load_model",
    "replay_checkpoint",
    "run_replay",
]
