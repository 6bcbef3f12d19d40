"""Benchmark of the campaign's execution: wall time for 0 (serial), 1, 2, ... Dask workers."""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path

from harness.campaign.draws import CampaignConfig
from harness.campaign.run import BATCH, batches, prepare, run_batch, warm_worker


def bench(n: int, duration: float, workers: Iterable[int], seed: int = 12345) -> list[dict]:
    """Wall time of an n-run campaign for each worker count (fresh output each, cluster start-up apart).

    Worker count 0 is the serial in-process loop (no Dask), the baseline of the speed-up.
    """
    import os

    from dask.distributed import Client, LocalCluster

    cfg = CampaignConfig(seed=seed, duration=duration)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        lib, p0, params = prepare(cfg, Path(tmp) / "warm")
        for w in workers:
            load0 = os.getloadavg()[0]
            if w == 0:
                warm_worker(lib)
                t1 = time.perf_counter()
                rows = sum((run_batch(lib, asdict(cfg), b, p0, params) for b in batches(list(range(n)), BATCH)), [])
                wall = time.perf_counter() - t1
                results.append({"workers": 0, "runs": n, "wall_s": wall, "runs_per_s": n / wall, "startup_s": 0.0,
                                "sim_s_per_wall_s": n * duration / wall, "load_before": load0})
                continue
            out = Path(tmp) / f"w{w}"
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
            client.run(warm_worker, lib)  # each worker loads the library once, outside the timing
            t_start = time.perf_counter() - t0
            prepare(cfg, out, params)
            t1 = time.perf_counter()
            bs = batches(list(range(n)), BATCH)
            futures = client.map(run_batch, [lib] * len(bs), [asdict(cfg)] * len(bs), bs, [p0] * len(bs),
                                 [params] * len(bs), pure=False)
            rows = sum(client.gather(futures), [])
            wall = time.perf_counter() - t1
            client.close()
            cluster.close()
            assert len(rows) == n
            results.append({"workers": w, "runs": n, "wall_s": wall, "runs_per_s": n / wall, "startup_s": t_start,
                            "sim_s_per_wall_s": n * duration / wall, "load_before": load0})
    base = next((r["wall_s"] for r in results if r["workers"] == 1), results[0]["wall_s"])
    for r in results:
        r["speedup"] = base / r["wall_s"]  # relative to 1 Dask worker
    return results
