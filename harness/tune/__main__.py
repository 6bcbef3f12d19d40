"""``python -m harness.tune``: see :mod:`harness.tune`."""

from harness.tune.cli import main

raise SystemExit(main())
