"""``python -m harness.campaign``: see :mod:`harness.campaign.cli`."""

from harness.campaign.cli import main

if __name__ == "__main__":
    # why this is enough for Dask: run_batch lives in harness.campaign.run, an importable module, so it
    # is pickled by reference (not by value from __main__) and each worker keeps its loaded library.
    raise SystemExit(main())
