"""Trajectory-grounded dense labels, their health per frame, storage and human review.

See ``catviz/labels/README.md``. Entry points: :func:`catviz.labels.labeler.label_recording`
(``catviz label``), :func:`catviz.labels.review.export_review` / ``import_review``
(``catviz review``) and :func:`catviz.labels.storage.load_labels` (per-frame records for
replay and training).
"""

from catviz.labels.storage import FrameLabels, load_labels, load_manifest

__all__ = ["FrameLabels", "load_labels", "load_manifest"]
