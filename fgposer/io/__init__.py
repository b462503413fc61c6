"""Readers and writers of external formats (BVH, OpenPose JSON, IMU vendor files, ...)."""
