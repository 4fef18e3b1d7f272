"""Evaluation (paper Sec. IV): the evaluators, their tables and the ablation (Table IV);
the metrics and positive masks they score with are :mod:`catviz.scoring`."""
