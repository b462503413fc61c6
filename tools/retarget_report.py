"""Retarget every BVH clip in a folder and print a per-clip table (markdown).

    .venv/bin/python tools/retarget_report.py [../shared/data/bvh]

Columns: frames at 60 Hz after the lead-in is dropped, the fitted subject height, the mean and
95th-percentile distance between our limb joints (hips, knees, ankles, shoulders, elbows,
wrists, head) and the BVH's own, the mean orientation difference of the matched bones, the
floor tilt levelled out, and the 95th percentile of |lowest sole point height| while a foot
is down (how well the feet stay on the floor).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from fgposer.io.bvh import read_bvh
from fgposer.sim.retarget import retarget


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/bvh")
    print("| clip | frames | height m | joint error cm (mean / p95) | bone orientation deg "
          "| floor tilt deg | sole height on floor cm (p95) | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for path in sorted(folder.glob("*.bvh")):
        t0 = time.perf_counter()
        _, r = retarget(read_bvh(path, drop_lead_in=True))
        print(f"| {r.name} | {r.frames} | {r.height_m:.2f} | {r.joint_error_cm_mean:.1f} / "
              f"{r.joint_error_cm_p95:.1f} | {r.orientation_error_deg_mean:.1f} | "
              f"{r.floor_tilt_deg:.1f} | {r.contact_sole_height_cm_p95:.1f} | "
              f"{time.perf_counter() - t0:.1f} |")


if __name__ == "__main__":
    main()
