"""The campaign's command line (``python -m harness.campaign``)."""

from __future__ import annotations

import json
import sys

from codegen.cli import Parser, int_at_least, output_dir, positive_float
from codegen.publish import report_dir, write_stamped
from harness.campaign.bench import bench
from harness.campaign.draws import FRICTION_KINDS, SENSOR_KINDS, CampaignConfig, load_params
from harness.campaign.run import execute
from harness.campaign.summary import report, summary_markdown

DESCRIPTION = "Monte-Carlo robustness campaign on the compiled fast simulator (``python -m harness.campaign``)."


def main(argv: list[str] | None = None) -> int:
    """Run (or resume, or extend) a campaign, then write its summary and figures; or benchmark it.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``); ``--help`` lists them.

    Returns
    -------
    int
        0; bad arguments exit with code 2 and one line on stderr.
    """
    ap = Parser(prog="python -m harness.campaign", description=DESCRIPTION)
    ap.add_argument("--n", type=int_at_least(1), default=100, help="runs: indices 0 .. n-1 (existing rows are skipped)")
    ap.add_argument("--seed", type=int_at_least(0), default=0)
    ap.add_argument("--out", type=output_dir, default=report_dir("campaign"),
                    help="the campaign's table, figures and summary.md (default report/campaign)")
    ap.add_argument("--workers", type=int_at_least(0), default=2,
                    help="LocalCluster worker processes; 0: serial in-process")
    ap.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (tcp://host:port)")
    ap.add_argument("--duration", type=positive_float("s"), default=10.0, help="simulated seconds per run")
    ap.add_argument("--kind", choices=("proposed", "ism"), default="proposed")
    ap.add_argument("--valve", choices=("poly", "iso"), default="iso", help="truth valve (iso: mismatched bench)")
    ap.add_argument("--sensors", choices=SENSOR_KINDS, default="bench",
                    help="bench: y and pressures with drawn noise, offset and delay (default); ideal: exact state")
    ap.add_argument("--heavy", action="store_true", help="moving mass 17-47 kg (the group's other bench)")
    ap.add_argument("--friction", choices=FRICTION_KINDS, default="mixed",
                    help="truth seal friction: mixed (drawn Coulomb F_c 0-80 N, half with a Stribeck peak, a quarter "
                         "of the runs LuGre; default), static (the static map only) or none (the [plant] values: "
                         "campaigns stored before the friction draws)")
    ap.add_argument("--publish", type=output_dir, default=None,
                    help="also write campaign_summary.md and figures/ here (`make publish`: docs)")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--bench", action="store_true", help="benchmark --n runs (default 1000) on 1 and 2 workers")
    args = ap.parse_args(argv)
    if args.bench:
        n = args.n if "--n" in (argv or sys.argv) else 1000
        import os

        res = bench(n, args.duration, (0, 1, 2))
        print(f"\nCampaign benchmark: {n} runs x {args.duration:g} s (proposed, iso valve, bench sensors), "
              f"LocalCluster, threads_per_worker=1; {os.cpu_count()} CPUs; workers 0 = serial, no Dask")
        print(f"{'workers':>8}{'wall [s]':>10}{'runs/s':>9}{'speed-up':>10}{'sim s/wall s':>14}{'start-up [s]':>14}"
              f"{'load avg':>10}")
        for r in res:
            print(f"{r['workers']:>8}{r['wall_s']:>10.2f}{r['runs_per_s']:>9.1f}{r['speedup']:>10.2f}"
                  f"{r['sim_s_per_wall_s']:>14.0f}{r['startup_s']:>14.2f}{r['load_before']:>10.2f}")
        print("speed-up relative to 1 Dask worker; start-up = cluster + library load, excluded from wall; "
              "load avg = 1-min load average before the row (other processes share the CPUs)")
        return 0
    cfg = CampaignConfig(seed=args.seed, duration=args.duration, kind=args.kind, valve=args.valve,
                         sensors=args.sensors, heavy=args.heavy, friction=args.friction)
    params = load_params()  # why once: the draws, the library and the report must see the same parameter set
    table = execute(cfg, args.n, args.out, workers=args.workers, scheduler=args.scheduler, params=params)
    sub = [r for r in table if r["index"] < args.n]
    if not args.no_plots:
        text = report(sub, cfg, args.out, args.publish, params)
    else:
        meta = json.loads((args.out / "campaign.json").read_text())
        text = summary_markdown(sub, cfg, meta.get("last_execution"), params, meta.get("sources"))
        write_stamped(args.out / "summary.md", text)
    print(text)
    return 0
