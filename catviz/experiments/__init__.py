"""What trains AND evaluates: the ablation table (``catviz ablate``). It sits above both
:mod:`catviz.train` and :mod:`catviz.eval`, which never import it."""
