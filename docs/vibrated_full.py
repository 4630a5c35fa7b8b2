"""The vibrated silo's full-scale measurement (issue 26), resumable: every run is cached by its keywords.

    nice -n 10 python3 docs/vibrated_full.py --cache runs/vibrated_cache --runs-only   # the runs (~45 CPU-min)
    python3 docs/vibrated_full.py --cache runs/vibrated_cache --out runs/vibrated_full  # runs (cached) + section
    python3 -m comparison.pipeline.claims update --from runs/vibrated_full/vibrated_claims.json  # into docs/claims.json

(~65 CPU-min of simulation: 210 vibrated runs of 2000 time units, 168 unvibrated reference runs of 200 and 24
flow runs; ~2 h on one core of a shared machine.) Widths added to the measured grid go in the scale's
``D_added`` (a list of tiers, each run after the ones before), runs added to a measured case in its
``replicates_added``: both run after what is measured, so the runs already cached keep their seeds. Run it from a checkout with
``PYTHONPATH=.`` if another copy of the package is installed.

The seed is the one ``egress reproduce --scale full --only vibrated`` gives the study (root 2006), so that
command recomputes the same runs and numbers; this script only adds the cache (a stopped measurement
resumes where it stopped) and, with ``--docs``, copies the section's tables and claims to docs/vibrated_full/.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from comparison.commands.reproduce import study_seed
from comparison.pipeline.claims import claims_to_json
from comparison.pipeline.progress import Progress
from comparison.studies import vibrated as vs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=Path("runs/vibrated_full"))
    ap.add_argument("--root-seed", type=int, default=2006)
    ap.add_argument("--scale", default="full", choices=sorted(vs.SCALES))
    ap.add_argument("--runs-only", action="store_true", help="only run (and cache) the simulations")
    ap.add_argument("--docs", type=Path, default=None, help="copy the tables, claims and markdown here")
    a = ap.parse_args()
    seed = study_seed(a.root_seed, "vibrated")
    cfg = vs.SCALES[a.scale]
    t0 = time.perf_counter()
    with Progress("vibrated full", min_interval=30.0) as pr:
        if a.runs_only:
            vs.reference_runs(seed=seed, cfg=cfg, workers=1, progress=pr.sub(0.0, 0.08), cache=a.cache)
            vs.flow_data(seed=seed, cfg=cfg, workers=1, progress=pr.sub(0.08, 0.12), cache=a.cache)
            vs.arrest_runs(seed=seed, cfg=cfg, workers=1, progress=pr.sub(0.12, 1.0), cache=a.cache)
            print(f"runs done in {time.perf_counter() - t0:.0f} s wall")
            return
        sec = vs.reproduce(a.out, scale=a.scale, seed=seed, workers=1, progress=pr, cache=a.cache)
    (a.out / "vibrated.md").write_text(sec.markdown)
    # the schema of docs/claims.json: `python3 -m comparison.pipeline.claims update --from` reads it
    (a.out / "vibrated_claims.json").write_text(json.dumps(claims_to_json(sec.claims), indent=1))
    if a.docs is not None:
        a.docs.mkdir(parents=True, exist_ok=True)
        for f in list(sec.files) + ["vibrated.md", "vibrated_claims.json"]:
            shutil.copy2(a.out / f, a.docs / f)
    print(f"section written to {a.out} in {time.perf_counter() - t0:.0f} s wall")


if __name__ == "__main__":
    main()
