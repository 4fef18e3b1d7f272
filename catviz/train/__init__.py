"""Training: the CAT decoder objective (paper III-C), its loop, feature caching and the
lite encoder/segmenter pretraining on catworld ground truth.

``catviz train`` is :func:`catviz.train.entry.train_command`.
"""
