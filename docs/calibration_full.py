"""The calibration's full scale (issue 23) as docs: tables and claims of a finished (or stopped)
``egress reproduce --scale full --only calibration`` run.

    egress reproduce --scale full --only calibration --out runs/calibration_full   # ~25 min of 2 cores for parts 1-5
    python3 docs/calibration_full.py RUN_DIR [--docs docs/calibration_full]

RUN_DIR is the run's output directory, or its staging directory while it still runs its part 6 (the
earlier issues' parts, which the claims do not use): the transfer tables of parts 2-4 and the
clogging tables of part 5 are final once written. The claims are made from those tables by the
section's own claim functions (``comparison.studies.calibration._claims`` and ``clogging_claims``) at the full scale, under the
``calibration.full_*`` ids (``at_scale``), and written as ``calibration_claims.json`` beside the
tables, ready for ``python3 -m comparison.pipeline.claims update --from docs/calibration_full/calibration_claims.json``.
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import pandas as pd

from comparison.calibrate import transfer as tf
from comparison.commands.reproduce import study_seed
from comparison.pipeline.claims import claims_to_json
from comparison.studies import calibration as cs

FILES = ("calibration_transfer_hopper.csv", "calibration_transfer_hopper_summary.csv",
         "calibration_transfer_rooms.csv", "calibration_transfer_rooms_summary.csv", "calibration_transfer.csv",
         "calibration_clogging.csv", "calibration_clogging_threshold.csv", "calibration_diagnostics.csv",
         "calibration_transfer_hopper.png", "calibration_transfer_rooms.png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--docs", type=Path, default=Path("docs/calibration_full"))
    ap.add_argument("--root-seed", type=int, default=2006)
    a = ap.parse_args()
    if not a.run_dir.is_dir():
        ap.error(f"run_dir: {a.run_dir} is not a directory (the run's --out, or its .staging-* directory)")
    missing = [f for f in FILES if not (a.run_dir / f).exists()]
    if missing:
        ap.error(f"run_dir: {a.run_dir} lacks {', '.join(missing)} (parts 1-5 of the full calibration not finished)")
    seed = study_seed(a.root_seed, "calibration")
    claims, summaries = [], {}
    for group in ("hopper", "rooms"):
        tab = pd.read_csv(a.run_dir / f"calibration_transfer_{group}.csv", keep_default_na=True)
        tab["unidentified"] = tab["unidentified"].fillna("")
        # the summary from the per-record table with today's rules (transfer.outflow_errors), not the run's copy
        summaries[group] = tt = tf.transfer_table(tab)
        claims += [cs.at_scale(c) for c in cs._claims(tab, tt, group, "full", seed)]
    # part 5: clogging threshold and the avalanche and lapse comparisons at clogging widths
    clog = pd.read_csv(a.run_dir / "calibration_clogging.csv")
    thr = pd.read_csv(a.run_dir / "calibration_clogging_threshold.csv")
    claims += [cs.at_scale(c) for c in cs.clogging_claims(clog, thr, "full", seed)]
    a.docs.mkdir(parents=True, exist_ok=True)
    for f in FILES:
        if a.run_dir.resolve() != a.docs.resolve():
            shutil.copy2(a.run_dir / f, a.docs / f)
    from figures.calibration import draw_transfer

    for group, tt in summaries.items():
        tt.to_csv(a.docs / f"calibration_transfer_{group}_summary.csv", index=False)
        tab = pd.read_csv(a.docs / f"calibration_transfer_{group}.csv", keep_default_na=True)
        what = "width" if group == "hopper" else "room"
        draw_transfer(tf.outflow_errors(tab), a.docs / f"calibration_transfer_{group}.png",
                      title=f"{group}, leave one {what} out (full scale): held-out outflow error per record and law")
    (a.docs / "calibration_claims.json").write_text(json.dumps(claims_to_json(claims), indent=1))
    print(f"{len(claims)} claims and {len(FILES)} files in {a.docs}")


if __name__ == "__main__":
    main()
