"""``catviz export``: each recording's model maps and masks as one ``.npz``
(:mod:`catviz.export.npz`)."""
