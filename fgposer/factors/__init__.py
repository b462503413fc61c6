"""The estimator's cost terms as GTSAM factors.

Each term has a pure, vectorised residual function with analytic Jacobians (what the tests
exercise) and a builder that wraps it into one ``gtsam.CustomFactor`` per frame, vectorised
over that term's measurements. All of a frame's factors share one forward-kinematics
evaluation per linearisation point (:class:`fgposer.factors.frame.FrameCache`).

Variables (docs/design.md §4): ``X(t)`` a ``gtsam.Pose3`` (T_world_pelvis), ``Q(t)`` the joint
angles (a vector of the Skeleton's DoF, rad); in the window ``Y(t)`` too, the correction of the
IMU world's heading (a 1-vector, rad; ``fgposer.factors.imu_world_yaw``).
"""

from gtsam.symbol_shorthand import Q, X, Y

__all__ = ["Q", "X", "Y"]
