"""`vfi-teleop experiment NAME [--json] [--out DIR]`: run, then print a table or JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def run(name: str, as_json: bool, out: str | None) -> int:
    from .experiments import run_dvrk_beta, run_infant

    out_dir = None
    if out is not None:
        out_dir = Path(out)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"vfi-teleop experiment: --out {out!r}: cannot create the folder ({exc.strerror})", file=sys.stderr)
            return 2
    result = run_dvrk_beta(out=out_dir) if name == "dvrk-beta" else run_infant(out=out_dir)
    if as_json:
        print(json.dumps(result))
        return 0
    if name == "dvrk-beta":
        print(f"dVRK peg transfer, last target {result['overlap_mm']:.0f} mm past the safe shaft distance")
        print(f"{'beta':>6} {'left err mm':>12} {'right err mm':>13} {'peak F N':>9} {'final F N':>10}"
              f" {'min shaft mm':>13} {'safe mm':>8} {'pegs':>5}")
        for r in result["runs"]:
            print(f"{r['beta']:>6} {r['left_error_mm']:>12.3f} {r['right_error_mm']:>13.3f} {r['peak_force_n']:>9.2f}"
                  f" {r['final_force_n']:>10.2f} {r['min_shaft_distance_mm']:>13.4f}"
                  f" {r['safe_shaft_distance_mm']:>8.1f} {r['pegs_reached']:>3}/5")
    else:
        print("Infant peg transfer")
        for r in result["entry_sphere"]:
            print(f"  {r['robot']}: entry sphere radius {r['radius_mm']:.3f} mm, max shaft distance "
                  f"{r['max_distance_mm']:.4f} mm, max violation {r['max_violation_mm']:.5f} mm")
        p = result["planes"]
        print(f"  cuboid planes (12): worst violation {p['max_violation_mm']:.5f} mm ({p['worst']})")
        print(f"  smallest joint-limit margin {result['joint_limit_margin_min']:.4f} rad")
    if out_dir is not None:
        print(f"CSV, PNG and MCAP files in {out_dir}")
    return 0
