"""Physical constants shared by the simulator, the estimator and the importers.

Two values of gravity, for two different things:

- :data:`GRAVITY_M_S2` (9.81 m/s²) is the world model: gravity is g = (0, 0, -9.81) m/s² in
  the world frame (docs/design.md §4). The simulator writes specific force with it, the
  estimator's acceleration term and calibration take it back out, and the importers use it
  to turn a file's free (gravity-removed) acceleration into specific force, so that all of
  them agree exactly. It is the rounded value on purpose, not standard gravity.
- :data:`STANDARD_GRAVITY_M_S2` (9.80665 m/s², 1 g by definition) is a unit: it converts an
  acceleration written in g to m/s². It is never the world's gravity.
"""

from __future__ import annotations

import numpy as np

GRAVITY_M_S2 = 9.81
"""|g| of the world model, m/s² (docs/design.md §4)."""

GRAVITY_WORLD_M_S2 = np.array([0.0, 0.0, -GRAVITY_M_S2])
"""g (3,) m/s² in the world frame (z up): (0, 0, -GRAVITY_M_S2). Read-only."""
GRAVITY_WORLD_M_S2.flags.writeable = False

STANDARD_GRAVITY_M_S2 = 9.80665
"""1 g in m/s² (standard gravity), for accelerations given in units of g."""
