"""The learned pose prior: its model file, its residual and Jacobian, its factor, its fit."""

import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest

from fgposer.body import Skeleton
from fgposer.body.pose_prior import PosePrior, load_pose_prior, pose_prior_residual
from fgposer.errors import FgposerError
from fgposer.factors import Q
from fgposer.factors.pose_prior import PosePriorWeights, pose_prior_factor

ROOT = Path(__file__).resolve().parents[1]


def synthetic(D=5, K=3, seed=0) -> PosePrior:
    rng = np.random.default_rng(seed)
    means = rng.normal(scale=2.0, size=(K, D))
    chol = np.stack([np.linalg.cholesky(np.linalg.inv(a @ a.T + 0.1 * np.eye(D)))
                     for a in rng.normal(scale=0.3, size=(K, D, D))])
    return PosePrior(np.array([0.5, 0.3, 0.2])[:K], means, chol,
                     tuple(f"dof{i}" for i in range(D)))


def test_the_shipped_prior_fits_our_skeleton_and_likes_standing_over_nonsense():
    skel = Skeleton.from_height(1.75)
    prior = load_pose_prior(dof_names=skel.dof_names)
    assert prior.n_components >= 2 and len(prior.sources) >= 20  # fitted on bvh-train/
    assert all("cmu" in s for s in prior.sources)
    stand = skel.zero_pose()
    stand[skel.dof_index("l_shoulder_abduction")] = stand[
        skel.dof_index("r_shoulder_abduction")] = -np.pi / 2.5  # arms down
    broken = stand.copy()
    broken[skel.dof_index("l_knee_flexion")] = -1.0  # a knee bent backwards
    broken[skel.dof_index("spine2_flexion")] = 1.2
    assert prior.component_costs(stand).min() < prior.component_costs(broken).min() - 10


def test_residual_is_zero_at_a_mean_and_its_jacobian_is_exact():
    prior = synthetic()
    for k in range(prior.n_components):
        r, _ = pose_prior_residual(prior.means[k], prior, k)
        np.testing.assert_allclose(r, 0.0, atol=1e-12)
        assert prior.best_component(prior.means[k]) == k  # well separated means
    rng = np.random.default_rng(1)
    q, k = rng.normal(size=(4, 5)), np.array([0, 2, 1, 2])
    r, J = pose_prior_residual(q, prior, k, scale=2.0)
    eps = 1e-6
    for d in range(5):
        dq = np.zeros(5)
        dq[d] = eps
        num = (pose_prior_residual(q + dq, prior, k, 2.0)[0]
               - pose_prior_residual(q - dq, prior, k, 2.0)[0]) / (2 * eps)
        np.testing.assert_allclose(J[..., d], num, atol=1e-8)
    # the whitened residual's square is the component's Mahalanobis distance
    cov = np.linalg.inv(prior.precisions_cholesky[1] @ prior.precisions_cholesky[1].T)
    d = q[2] - prior.means[1]
    np.testing.assert_allclose((r[2] ** 2).sum() * 4.0, d @ np.linalg.solve(cov, d))


def test_factor_error_is_half_lambda_squared_residual():
    prior = synthetic()
    weights = PosePriorWeights(enabled=True, lam=0.3, scale=1.5)
    factor = pose_prior_factor(7, prior, 2, weights)
    q = np.random.default_rng(2).normal(size=5)
    values = gtsam.Values()
    values.insert(Q(7), q)
    r, _ = pose_prior_residual(q, prior, 2, 1.5)
    assert factor.error(values) == pytest.approx(0.5 * 0.3 * (r**2).sum(), rel=1e-10)
    assert pose_prior_factor(7, prior, 2, PosePriorWeights(enabled=False)) is None


def test_a_bad_prior_file_names_the_file_and_the_field(tmp_path):
    path = tmp_path / "prior.npz"
    np.savez(path, weights=np.ones(2), means=np.zeros((2, 3)))
    with pytest.raises(FgposerError, match=r"prior.npz: no array 'precisions_cholesky'"):
        load_pose_prior(path)
    np.savez(path, weights=np.ones(2), means=np.zeros((2, 3)),
             precisions_cholesky=np.zeros((2, 3, 2)), dof_names=np.array(["a", "b", "c"]))
    with pytest.raises(FgposerError, match=r"precisions_cholesky \(2, 3, 3\)"):
        load_pose_prior(path)
    np.savez(path, weights=np.ones(2), means=np.zeros((2, 3)),
             precisions_cholesky=np.tile(np.eye(3), (2, 1, 1)), dof_names=np.array(["a", "b", "c"]))
    with pytest.raises(FgposerError, match="refit it"):
        load_pose_prior(path, dof_names=("a", "b", "x"))
    path.write_text("not a zip")
    with pytest.raises(FgposerError, match="cannot read the pose prior"):
        load_pose_prior(path)


def test_the_fitting_tool_writes_a_prior_that_loads(bvh_dir, tmp_path):
    pytest.importorskip("sklearn", reason="the fitting tool needs scikit-learn (the fit extra)")
    train = bvh_dir.parent / "bvh-train"
    if not train.is_dir():
        pytest.skip(f"{train} is not there (../shared/data beside the repository)")
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("walk_cmu07_01", "brisk_walk_cmu07_12"):
        (folder / f"{name}.bvh").symlink_to(train / f"{name}.bvh")
    out = tmp_path / "gmm.npz"
    subprocess.run([sys.executable, str(ROOT / "tools" / "fit_pose_prior.py"), str(folder),
                    "-o", str(out), "--components", "2"], check=True, capture_output=True)
    prior = load_pose_prior(out, Skeleton.from_height(1.75).dof_names)
    assert prior.n_components == 2 and len(prior.sources) == 2
    assert not out.with_name("gmm.npz.partial").exists()


def test_the_marginal_is_each_components_gaussian_over_the_kept_dofs():
    prior = synthetic()
    keep = np.array([True, False, True, True, False])
    sub = prior.marginal(keep)
    assert sub.dof_names == ("dof0", "dof2", "dof3")
    for k in range(prior.n_components):
        U = prior.precisions_cholesky[k]
        cov = np.linalg.inv(U @ U.T)[np.ix_(keep, keep)]
        V = sub.precisions_cholesky[k]
        np.testing.assert_allclose(V @ V.T, np.linalg.inv(cov), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(sub.means[k], prior.means[k][keep])


def test_the_prior_acts_on_the_joints_no_pair_of_imus_measures():
    from fgposer.body.segments import canonical_segment
    from fgposer.factors.pose_prior import unmeasured_dofs
    from fgposer.imu import load_sensor_layout

    skel = Skeleton.from_height(1.75)

    def free_joints(layout):
        bones = [skel.joint_index(canonical_segment(s))
                 for s in load_sensor_layout(layout).segments.values()]
        free = unmeasured_dofs(skel, bones)
        return {skel.joint_names[skel.dof_joint[i]] for i in np.flatnonzero(free)}

    thirteen = free_joints("totalcapture13")
    assert {"l_hip", "l_knee", "l_ankle", "r_elbow"}.isdisjoint(thirteen)  # between two IMUs
    assert {"spine1", "spine2", "l_clavicle", "l_toe", "r_wrist"} <= thirteen
    assert {"l_hip", "l_knee", "r_elbow"} <= free_joints("sparse6")


def test_a_factor_over_some_dofs_leaves_the_others_free():
    prior = synthetic()
    keep = np.array([True, False, True, True, False])
    sub = prior.marginal(keep)
    weights = PosePriorWeights(enabled=True, lam=0.5)
    factor = pose_prior_factor(3, sub, 1, weights, np.flatnonzero(keep), 5)
    q = np.random.default_rng(3).normal(size=5)
    values = gtsam.Values()
    values.insert(Q(3), q)
    r, _ = pose_prior_residual(q[keep], sub, 1)
    assert factor.error(values) == pytest.approx(0.25 * (r**2).sum(), rel=1e-10)
    moved = q.copy()
    moved[~keep] += 1.0  # the DoFs the prior does not cover
    values.update(Q(3), moved)
    assert factor.error(values) == pytest.approx(0.25 * (r**2).sum(), rel=1e-10)


def test_a_weights_file_naming_a_missing_prior_fails_when_read(tmp_path):
    from fgposer.config import ConfigError
    from fgposer.estimator.methods import load_method

    path = tmp_path / "w.toml"
    path.write_text('[pose_prior]\nfile = "no-such-prior.npz"\n')
    with pytest.raises(ConfigError, match=r"w.toml: \[pose_prior\]: file: no pose prior file"):
        load_method("fixed-lag", config=path)
