"""What trains AND evaluates: the shipped model's reproduce run, the ablation
(``catviz ablate``) and Table IV. It sits above both :mod:`catviz.train` and
:mod:`catviz.eval`, which never import it."""
