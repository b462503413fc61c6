"""What may be wrong with a frame: the flags every estimated frame carries (``frames.csv``,
the timeline). The estimate goes on; the flags say where to look.

Below both the cost terms (``fgposer.factors``, which raise some of them) and the estimator
(which raises the others and writes them), so that neither imports the other for them.
"""

from __future__ import annotations

import enum


class Flag(enum.IntFlag):
    """Bits of a frame's flags."""

    NO_KEYPOINTS = 1  # no usable detection in any camera
    SENSOR_MISSING = 2  # an IMU had no sample for this frame
    NO_CONTACT = 4  # neither foot is down (both feet off the ground, or no foot sensors)
    RESTARTED = 8  # the divergence guard restarted the estimator at this frame
    REACQUIRED = 16  # the biweight rejected most detections, so they were all taken back
    LATE_DATA = 32  # live: a sample arrived out of order and was dropped before this frame
    # a source's clock jumped against the others' and was re-timed: live from the arrivals,
    # offline a camera's from its stamps and the feet's motion (estimator/clock_steps.py)
    CLOCK_STEP = 64


# the names as frames.csv and the timeline write them, in bit order
FLAG_NAMES: dict[int, str] = {int(flag): flag.name.lower() for flag in Flag}
