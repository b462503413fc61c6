"""Fit the pose prior: a Gaussian mixture over the joint angles of real motion.

    .venv/bin/python tools/fit_pose_prior.py ../shared/data/bvh-train -o configs/priors/pose_gmm.npz

Every BVH clip in the folder (``bvh-train/``: CMU trials kept apart from the reported
``bvh/`` clips) is retargeted to our skeleton; its joint angles, every second frame, and their
left-right mirror images are fitted by scikit-learn's ``GaussianMixture`` (full covariances,
as SMPLify's prior over CMU poses). The file holds the weights, means and the precisions'
Cholesky factors in our DoF order, the DoF names, and the clips it was fitted on with their
SHA-256; ``fgposer.body.pose_prior`` reads it (numpy only, no scikit-learn at run time).
Needs the ``fit`` extra (``pip install -e '.[fit]'``).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np


def main() -> None:
    from fgposer.io.bvh import read_bvh
    from fgposer.sim.retarget import retarget

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="a folder of BVH clips (bvh-train/)")
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--components", type=int, default=8)
    parser.add_argument("--every", type=int, default=2, help="keep every n-th frame")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--exclude", default="", help="comma-separated clip names to hold out")
    args = parser.parse_args()
    try:
        from sklearn.mixture import GaussianMixture
    except ModuleNotFoundError:
        parser.error("needs scikit-learn: pip install -e '.[fit]'")
    held_out = set(filter(None, args.exclude.split(",")))
    clips = [c for c in sorted(args.folder.glob("*.bvh")) if c.stem not in held_out]
    if not clips:
        parser.error(f"{args.folder}: no .bvh files to fit on")
    samples, sources, skeleton = [], [], None
    for path in clips:
        motion, report = retarget(read_bvh(path, drop_lead_in=True))
        skeleton = motion.skeleton
        q = motion.q[::args.every]
        samples += [q, skeleton.mirror_pose(q)]
        digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
        sources.append(f"{path.name} {digest}")
        print(f"{path.name}: {len(q)} frames, fit {report.joint_error_cm_mean:.1f} cm")
    data = np.concatenate(samples)
    gmm = GaussianMixture(args.components, covariance_type="full", reg_covar=1e-4,
                          random_state=args.seed, max_iter=500, n_init=2).fit(data)
    print(f"{len(data)} poses, {args.components} components, mean log-likelihood "
          f"{gmm.score(data):.2f}, weights {np.round(gmm.weights_, 3)}")
    partial = args.output.with_name(args.output.name + ".partial")
    with open(partial, "wb") as out:
        np.savez_compressed(out, weights=gmm.weights_, means=gmm.means_,
                            precisions_cholesky=gmm.precisions_cholesky_,
                            dof_names=np.array(skeleton.dof_names), sources=np.array(sources))
    partial.replace(args.output)  # whole or not at all
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
