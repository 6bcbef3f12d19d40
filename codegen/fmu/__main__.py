"""``python -m codegen.fmu``: see :mod:`codegen.fmu.cli`."""

import sys

from codegen.fmu.cli import main

sys.exit(main())
