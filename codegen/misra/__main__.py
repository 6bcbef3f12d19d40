"""``python -m codegen.misra``: see :mod:`codegen.misra.cli`."""

import sys

from codegen.misra.cli import main

if __name__ == "__main__":
    sys.exit(main())
