"""What a map is scored against and how: the positive masks (:mod:`catviz.scoring.positives`,
paper Sec. IV-A), the paper's metrics (:mod:`catviz.scoring.metrics`) and the mask overlap
scores of label health and the viewer (:mod:`catviz.scoring.overlap`). Training and
evaluation both use it; it imports neither."""
