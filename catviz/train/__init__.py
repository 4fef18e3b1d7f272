"""Training: the CAT decoder objective (paper III-C), its loop, feature caching and the
lite encoder/segmenter pretraining on catworld ground truth.

``catviz train`` is :func:`catviz.cli.train.train`; the work is
:func:`catviz.train.commands.run_training`.
"""
