"""The paper's experiments as scripts, outside the installed package: the shipped model's
reproduce run (``python experiments/reproduce.py``), Table IV over decoder seeds
(``experiments/table4.py``) and the training-length check (``experiments/length.py``).

They run from a checkout (they train and evaluate through ``catviz``'s commands and
library, and write into ``model/``); ``catviz ablate`` is the installed command for the
small ablation (:mod:`catviz.eval.ablation`).
"""
