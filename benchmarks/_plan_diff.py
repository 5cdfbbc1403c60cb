"""Where two plan.json files differ, timings aside: the check behind ``benchmarks/cli.py --check`` (a plan must
come out the same whatever made it faster).

    python benchmarks/_plan_diff.py OLD/plan.json NEW/plan.json [--rel 1e-3]

Prints ``identical`` (every number equal to the bit), ``within REL`` (numbers equal to ``--rel``, every other
value equal) or each differing path with both values, and exits 1 then.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: Keys whose values are wall-clock timings of the run that made the plan, not figures of the plan.
TIMING_KEYS = frozenset({"plan_wall_s", "leg_solve_wall_s"})


def differences(old, new, rel: float = 0.0, path: str = "") -> tuple[list[str], bool]:
    """The paths where ``old`` and ``new`` differ by more than ``rel`` (relative), and whether any number differs
    at all (bitwise) beyond the timings."""
    if isinstance(old, dict) and isinstance(new, dict):
        out, inexact = [], False
        for key in sorted(set(old) | set(new)):
            if key in TIMING_KEYS:
                continue
            if key not in old or key not in new:
                out.append(f"{path}/{key}: only in {'new' if key in new else 'old'}")
                continue
            sub, off = differences(old[key], new[key], rel, f"{path}/{key}")
            out += sub
            inexact |= off
        return out, inexact
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            return [f"{path}: {len(old)} items against {len(new)}"], True
        out, inexact = [], False
        for k, (a, b) in enumerate(zip(old, new)):
            sub, off = differences(a, b, rel, f"{path}[{k}]")
            out += sub
            inexact |= off
        return out, inexact
    numbers = (int, float)
    if isinstance(old, numbers) and isinstance(new, numbers) and not isinstance(old, bool):
        if old == new or (math.isnan(old) and math.isnan(new)):
            return [], False
        close = math.isclose(old, new, rel_tol=rel, abs_tol=1e-9)
        return ([] if close else [f"{path}: {old!r} against {new!r}"]), True
    return ([] if old == new else [f"{path}: {old!r} against {new!r}"]), old != new


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--rel", type=float, default=1e-3, help="relative tolerance on numbers (default 1e-3)")
    args = ap.parse_args(argv)
    out, inexact = differences(json.loads(args.old.read_text()), json.loads(args.new.read_text()), args.rel)
    for line in out[:40]:
        print(line)
    if out:
        print(f"{len(out)} differences beyond {args.rel:g}")
        return 1
    print("identical" if not inexact else f"within {args.rel:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
