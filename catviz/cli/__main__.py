"""``python -m catviz.cli ...``: the same as the ``catviz`` console script."""

from catviz.cli.app import main

main()
