"""A learned pose prior: a Gaussian mixture over the joint angles of real motion.

The mixture (weights w_k, means mu_k, precisions' Cholesky factors U_k with
Sigma_k^-1 = U_k U_k^T, in our DoF order) is fitted offline by ``tools/fit_pose_prior.py`` on
``bvh-train/`` (CMU trials disjoint from the reported clips) and shipped as
``configs/priors/pose_gmm.npz``. As SMPLify's prior over CMU poses, the cost of a pose is
that of its most likely component (the max-component approximation of the mixture's negative
log-likelihood, which keeps it a sum of squares):

    E(q) = min_k  0.5 |U_k^T (q - mu_k)|^2 - log w_k - log det U_k

Only numpy is needed here; scikit-learn is used by the fitting tool alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgposer.config import config_path
from fgposer.errors import FgposerError

SHIPPED = "priors/pose_gmm.npz"


@dataclass(frozen=True, eq=False)
class PosePrior:
    """K components over D joint angles: ``weights`` (K,), ``means`` (K, D) rad,
    ``precisions_cholesky`` (K, D, D) rad^-1, ``dof_names`` (D,), ``sources`` what it was
    fitted on (file and SHA-256 prefix per clip)."""

    weights: np.ndarray
    means: np.ndarray
    precisions_cholesky: np.ndarray
    dof_names: tuple[str, ...]
    sources: tuple[str, ...] = ()

    @property
    def n_components(self) -> int:
        return len(self.weights)

    def component_costs(self, q: np.ndarray) -> np.ndarray:
        """(..., K) each component's cost at poses ``q`` (..., D)."""
        d = np.asarray(q, dtype=float)[..., None, :] - self.means  # (..., K, D)
        white = np.einsum("...kd,kde->...ke", d, self.precisions_cholesky)
        log_det = np.log(np.abs(np.diagonal(self.precisions_cholesky, axis1=1, axis2=2))).sum(-1)
        return 0.5 * (white**2).sum(-1) - np.log(self.weights) - log_det

    def best_component(self, q: np.ndarray) -> np.ndarray:
        """(...,) int, the most likely component at each pose."""
        return np.argmin(self.component_costs(q), axis=-1)

    def marginal(self, keep: np.ndarray) -> PosePrior:
        """The mixture over the DoFs ``keep`` (D,) bool alone: each component's mean and
        covariance restricted to them (a Gaussian's marginal), the weights unchanged."""
        keep = np.asarray(keep, dtype=bool)
        cov = np.linalg.inv(self.precisions_cholesky @ np.swapaxes(self.precisions_cholesky,
                                                                   1, 2))
        sub = cov[:, keep][:, :, keep]
        # precision = U U^T with U upper-triangular, as scikit-learn stores it
        chol = np.stack([np.linalg.inv(np.linalg.cholesky(c)).T for c in sub])
        return PosePrior(self.weights, self.means[:, keep], chol,
                         tuple(n for n, k in zip(self.dof_names, keep, strict=True) if k),
                         self.sources)


def pose_prior_residual(q: np.ndarray, prior: PosePrior, k: np.ndarray, scale: float = 1.0):
    """Whitened residuals (..., D) U_k^T (q - mu_k) / scale and their Jacobians (..., D, D)
    with respect to q (constant: U_k^T / scale), for poses ``q`` (..., D) and their chosen
    components ``k`` (...,). ``scale`` > 1 widens every component by that factor."""
    k = np.asarray(k)
    U = prior.precisions_cholesky[k]  # (..., D, D)
    J = np.swapaxes(U, -1, -2) / scale
    r = np.einsum("...de,...e->...d", J, np.asarray(q, dtype=float) - prior.means[k])
    return r, J


def load_pose_prior(path: str | Path | None = None, dof_names: tuple[str, ...] | None = None
                    ) -> PosePrior:
    """Read a prior file (the shipped one by default). FgposerError naming the file and the
    field for a missing or malformed array, or DoF names other than ``dof_names``."""
    path = Path(path) if path else config_path(SHIPPED)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError) as err:
        raise FgposerError(f"{path}: cannot read the pose prior ({err})") from None
    for key in ("weights", "means", "precisions_cholesky", "dof_names"):
        if key not in arrays:
            raise FgposerError(f"{path}: no array {key!r} (a pose prior has weights, means, "
                               f"precisions_cholesky and dof_names)")
    w, mu, U = (np.asarray(arrays[k], dtype=float) for k in
                ("weights", "means", "precisions_cholesky"))
    names = tuple(str(n) for n in arrays["dof_names"])
    K, D = len(w), len(names)
    if w.shape != (K,) or mu.shape != (K, D) or U.shape != (K, D, D):
        raise FgposerError(f"{path}: expected weights ({K},), means ({K}, {D}) and "
                           f"precisions_cholesky ({K}, {D}, {D}) for {D} DoF names, got "
                           f"{w.shape}, {mu.shape}, {U.shape}")
    if not (np.isfinite(w).all() and np.isfinite(mu).all() and np.isfinite(U).all()
            and (w > 0).all()):
        raise FgposerError(f"{path}: weights, means and precisions_cholesky must be finite, "
                           f"the weights positive")
    if dof_names is not None and names != tuple(dof_names):
        raise FgposerError(f"{path}: fitted on DoFs {', '.join(names[:3])}, ... ({D}); the "
                           f"skeleton has {len(dof_names)} other DoFs: refit it "
                           f"(tools/fit_pose_prior.py)")
    sources = tuple(str(s) for s in arrays.get("sources", ()))
    return PosePrior(w / w.sum(), mu, U, names, sources)
