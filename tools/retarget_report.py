"""Retarget every BVH clip in a folder and print a per-clip table (markdown).

    .venv/bin/python tools/retarget_report.py [../shared/data/bvh]

Columns: frames at 60 Hz after the lead-in is dropped, the fitted subject height, the mean and
95th-percentile distance between our limb joints (hips, knees, ankles, shoulders, elbows,
wrists, head) and the BVH's own, the mean orientation difference of the matched bones, the
floor tilt levelled out, the 95th percentile of |lowest sole point height| while a foot is
down (how well the feet stay on the floor), the DoFs furthest beyond configs/rom.toml, and
the self-check's verdict (``retarget.check_retarget``: "refused" needs ``--beyond-rom``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from fgposer.errors import FgposerError
from fgposer.io.bvh import read_bvh
from fgposer.sim.retarget import MAX_ROM_EXCESS_DEG, check_retarget, joint_mapping, retarget


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "../shared/data/bvh")
    print("| clip | frames | height m | joint error cm (mean / p95) | bone orientation deg "
          "| floor tilt deg | sole height on floor cm (p95) | beyond the table, deg | "
          "self-check | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for path in sorted(folder.glob("*.bvh")):
        t0 = time.perf_counter()
        bvh = read_bvh(path, drop_lead_in=True)
        _, r = retarget(bvh, check=False)
        seconds = time.perf_counter() - t0
        try:
            check_retarget(r, bvh, joint_mapping(bvh))
            verdict = "ok"
        except FgposerError:
            verdict = "refused"
        beyond = ", ".join(f"{d} {e:.0f}" for d, e in r.rom_excess_deg.items()
                           if e > MAX_ROM_EXCESS_DEG / 2) or "-"
        print(f"| {r.name} | {r.frames} | {r.height_m:.2f} | {r.joint_error_cm_mean:.1f} / "
              f"{r.joint_error_cm_p95:.1f} | {r.orientation_error_deg_mean:.1f} | "
              f"{r.floor_tilt_deg:.1f} | {r.contact_sole_height_cm_p95:.1f} | {beyond} | "
              f"{verdict} | {seconds:.1f} |", flush=True)


if __name__ == "__main__":
    main()
