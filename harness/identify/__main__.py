"""``python -m harness.identify``: see :mod:`harness.identify.cli`."""

from harness.identify.cli import main

raise SystemExit(main())
