"""``python -m codegen.target``: see :mod:`codegen.target.cli`."""

import sys

from codegen.target.cli import main

sys.exit(main())
