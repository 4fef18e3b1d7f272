"""Robot traversability vectors from a vision-language model, as the paper derives them.

:mod:`~catviz.vlm.prompt` builds the question (robot description, the C classes with
their definitions, the answer format), :mod:`~catviz.vlm.parse` reads an answer into C
scores in [0, 1] (or says which class it cannot read), :mod:`~catviz.vlm.frames`
samples the dataset's frames, :mod:`~catviz.vlm.model` runs a transformers chat VLM and
:mod:`~catviz.vlm.derive` puts them together for ``catviz profiles derive``.
"""
