"""Simulated camera rigs: cameras on a ring around the capture area.

Frames (docs/design.md §2): world z up with the floor at z = 0; cameras are OpenCV cameras built
with :meth:`fgposer.camera.Camera.look_at` (no roll). An azimuth is measured in the floor
plane, counter-clockwise seen from above (about +z), from the world +x axis unless said
otherwise: a camera at azimuth a sits at centre + radius (cos a, sin a) and looks back at the
centre.

Default ring (``ring_cameras``): 1920 x 1080 px, fx = 1400 px (a 69 x 42 deg field of view,
a typical lab lens), 5.5 m from the centre, 1.4 m above the floor, aimed at a point 0.9 m
above the centre (the pelvis height of an adult). Checked in tests/test_sim_cameras.py: a
1.75 m person standing or walking anywhere within 2 m of the centre, T-pose arms included,
stays inside the image of every camera with a 20 px margin. (At 4.5 m the feet of a person 2 m
towards a camera fall below the image: they are 22 deg below the axis, the half field of view
is 21 deg.) The first camera sits at 45 deg, so a single camera sees a walk along +x
obliquely from the front left, as TotalCapture's cameras see their subjects.

Rig files (TOML, ``configs/cameras/lab4.toml`` is ``ring_cameras(4)``) are read and written by
:mod:`fgposer.io.camera_rig`; ``load_camera_rig`` and ``save_camera_rig`` are re-exported here
for the command line (``fgposer/cli/``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fgposer.camera import Camera
from fgposer.errors import FgposerError
from fgposer.geometry import check_finite, check_shape
from fgposer.sim.motion import Motion

RING_RADIUS_M = 5.5
RING_HEIGHT_M = 1.4
RING_LOOK_AT_HEIGHT_M = 0.9
RING_WIDTH_PX = 1920
RING_HEIGHT_PX = 1080
RING_FX_PX = 1400.0
# A single camera sees a walk along the reference direction from 45 deg to its left front.
RING_FIRST_AZIMUTH_DEG = 45.0
# Default margin (px) every body point keeps from the image border in cameras_for_motion.
FRAMING_MARGIN_PX = 20.0
# cameras_for_motion: the aim point's height as a fraction of the subject's standing height
# (0.9 m for 1.75 m, about the pelvis), the radius growth per framing step, and the net root
# displacement (m) above which the walking direction is the reference for azimuths.
LOOK_AT_HEIGHT_OF_STATURE = RING_LOOK_AT_HEIGHT_M / 1.75
_RADIUS_GROWTH = 1.05
# The default ring keeps a person 2 m from its centre in view: the nearest approach it allows.
_NEAREST_APPROACH_M = RING_RADIUS_M - 2.0
_MIN_DISPLACEMENT_M = 0.5


def ring_cameras(
    n: int,
    center_world: ArrayLike = (0.0, 0.0, 0.0),
    radius_m: float = RING_RADIUS_M,
    height_m: float = RING_HEIGHT_M,
    width_px: int = RING_WIDTH_PX,
    height_px: int = RING_HEIGHT_PX,
    fx_px: float = RING_FX_PX,
    first_azimuth_deg: float = RING_FIRST_AZIMUTH_DEG,
    look_at_height_m: float = RING_LOOK_AT_HEIGHT_M,
) -> list[Camera]:
    """``n`` cameras "cam0".."cam{n-1}" evenly spaced on a horizontal circle.

    Args:
        n: number of cameras (>= 1).
        center_world: (3,) m, the centre of the capture area on the floor; heights are
            measured from its z.
        radius_m: horizontal distance of every camera from the centre, m.
        height_m: camera height above the centre's z, m.
        width_px, height_px: image size, px; the principal point is the image centre.
        fx_px: focal length, px (fy = fx, no distortion).
        first_azimuth_deg: azimuth of cam0 from world +x, deg; camera i sits at
            first_azimuth_deg + 360 i / n.
        look_at_height_m: every camera aims at centre + (0, 0, look_at_height_m).
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise FgposerError(f"n: expected a positive number of cameras, got {n!r}")
    center = check_finite(check_shape(center_world, (3,), "center_world"), "center_world")
    for name, value in (("radius_m", radius_m), ("fx_px", fx_px)):
        if not np.isfinite(value) or value <= 0:
            raise FgposerError(f"{name}: expected a positive number, got {value!r}")
    target = center + np.array([0.0, 0.0, look_at_height_m])
    cameras = []
    for i in range(int(n)):
        azimuth = np.deg2rad(first_azimuth_deg + 360.0 * i / n)
        position = center + np.array(
            [radius_m * np.cos(azimuth), radius_m * np.sin(azimuth), height_m]
        )
        cameras.append(
            Camera.look_at(f"cam{i}", width_px, height_px, fx_px, position, target)
        )
    return cameras


def motion_heading_deg(motion: Motion) -> float:
    """Reference direction of a motion in the floor plane, deg from world +x.

    The direction of the root's net horizontal displacement, first to last frame, when that
    is longer than 0.5 m (a walk); otherwise the pelvis's forward axis (x) in the first frame
    (a motion in place faces somewhere).
    """
    p_xy = motion.T_world_pelvis[:, :2, 3]
    displacement = p_xy[-1] - p_xy[0]
    if np.linalg.norm(displacement) <= _MIN_DISPLACEMENT_M:
        displacement = motion.T_world_pelvis[0, :2, 0]
    if np.linalg.norm(displacement) < 1e-9:  # pelvis x axis vertical: no heading
        return 0.0
    return float(np.rad2deg(np.arctan2(displacement[1], displacement[0])))


def cameras_for_motion(
    motion: Motion,
    n: int,
    height_m: float = RING_HEIGHT_M,
    width_px: int = RING_WIDTH_PX,
    height_px: int = RING_HEIGHT_PX,
    fx_px: float = RING_FX_PX,
    first_azimuth_deg: float = RING_FIRST_AZIMUTH_DEG,
    look_at_height_m: float | None = None,
    margin_px: float = FRAMING_MARGIN_PX,
    min_radius_m: float = RING_RADIUS_M,
    max_radius_m: float = 100.0,
) -> list[Camera]:
    """A ring of ``n`` cameras that keeps the whole motion in view of every camera.

    The centre is the middle of the box around the root's horizontal path (on the floor,
    z = 0). Azimuths are measured from the motion's heading (:func:`motion_heading_deg`)
    rather than from world +x, so cam0 sees a walk from ``first_azimuth_deg`` off its
    direction whatever way the clip walks. The radius starts at ``min_radius_m`` (or at the
    path's extent + 3.5 m, if larger) and grows by 5% steps until every landmark of the
    skeleton (joint centres, face, hands, soles) in every frame projects at least
    ``margin_px`` inside every image; ValueError past ``max_radius_m``.
    ``look_at_height_m`` defaults to 0.51 times the subject's height (0.9 m at 1.75 m).
    Other arguments as in :func:`ring_cameras`. Deterministic.
    """
    p_xy = motion.T_world_pelvis[:, :2, 3]
    center = np.append(0.5 * (p_xy.min(axis=0) + p_xy.max(axis=0)), 0.0)
    extent_m = float(np.max(np.linalg.norm(p_xy - center[:2], axis=-1)))
    if look_at_height_m is None:
        look_at_height_m = LOOK_AT_HEIGHT_OF_STATURE * motion.skeleton.height_m
    azimuth_deg = motion_heading_deg(motion) + first_azimuth_deg
    points = motion.points_world(sorted(motion.skeleton.landmarks)).reshape(-1, 3)
    radius_m = max(min_radius_m, extent_m + _NEAREST_APPROACH_M)
    while radius_m <= max_radius_m:
        cameras = ring_cameras(n, center, radius_m, height_m, width_px, height_px, fx_px,
                               azimuth_deg, look_at_height_m)
        if all(np.all(camera.visible(points, margin_px)) for camera in cameras):
            return cameras
        radius_m *= _RADIUS_GROWTH
    raise FgposerError(
        f"cameras_for_motion: motion {motion.name!r} (root path within {extent_m:.1f} m of its "
        f"centre) does not fit in a {width_px} x {height_px} px image with fx = {fx_px} px "
        f"from any radius up to max_radius_m = {max_radius_m} m"
    )
