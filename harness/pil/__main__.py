"""``python -m harness.pil``: see :mod:`harness.pil.cli`."""

import sys

from harness.pil.cli import main

sys.exit(main())
