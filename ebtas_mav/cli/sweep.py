"""``ebtas sweep CONFIG``: a grid of scenarios x strategies x seeds into one results table (see
:mod:`ebtas_mav.sweep`)."""
from __future__ import annotations

import argparse
from pathlib import Path

from .common import print_table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="plan a grid of scenarios x strategies x seeds into a results table",
                       description="Plan every cell (scenario x strategy x seed) of the sweep CONFIG (TOML) and "
                                   "collect one row per cell in a CSV (or Parquet, with pyarrow) table.  Cells "
                                   "already in the output file are not recomputed, so an interrupted sweep "
                                   "resumes.  Cells run on a local process pool, or on a Dask distributed "
                                   "cluster with --dask.")
    p.add_argument("config", type=Path, help="sweep config (TOML); see examples/sweep-small.toml")
    p.add_argument("--out", type=Path, default=None,
                   help="results table (.csv or .parquet; default: the config's `out`, else <config>-results.csv "
                        "in the current directory)")
    p.add_argument("--workers", type=int, default=None,
                   help="local processes, one cell each (default: the CPU count; 1 = in this process)")
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the cells on the Dask distributed scheduler at ADDRESS (e.g. tcp://127.0.0.1:8786)")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..errors import ScenarioError
    from ..sweep import SUMMARY_HEADERS, load_sweep_config, run_sweep, summarise

    if args.dask is not None and args.workers is not None:
        raise ScenarioError("--dask and --workers exclude each other (the cluster decides its workers)")
    config = load_sweep_config(args.config)
    out = args.out or config.out or Path(f"{args.config.stem}-results.csv")
    result = run_sweep(config, out, workers=args.workers, dask_address=args.dask)
    print(f"sweep {config.name}: {len(result.ran)} cell(s) planned, {len(result.skipped)} already in {out}")
    print_table(SUMMARY_HEADERS, summarise(result.rows))
    failed = [r for r in result.rows if r["status"] != "ok"]
    for r in failed:
        print(f"  failed {r['cell']}: {r['message']}")
    print(f"wrote {out}")
    return 0
