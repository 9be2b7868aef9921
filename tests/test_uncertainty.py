"""Reported uncertainty and the ambiguity decision, tested directly by Monte Carlo (issue 18).

The localisation core on the paper arm, with exact wrenches from known contacts plus Gaussian noise
of a known covariance. Sharp statistics (20 000 trials) so that a 10 % error in a reported sigma,
or a chi-square whose covariance leaves a term out, fails:

- 2 point_std_mm and 2 direction_std_deg hold the truth 95.45 % of the time (their definition);
  with 20 000 trials the coverage's standard error is 0.0015, and scaling the sigmas by 0.9 or
  1.1 moves it to 0.928 or 0.973 (measured), outside the band 0.945-0.965.
- The joint-torque chi-square of the true link is chi-square with n_joints = 3 degrees of freedom
  exactly: the prediction is linear in the wrench, so with S = torque_cov + G Σ Gᵀ the whitened
  misfit is standard normal (Kolmogorov-Smirnov against scipy's chi2(3)).
- The wls fit's residual is chi-square with 1 degree of freedom (6 measurements, 5 parameters;
  to first order).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from collision_sensing.core.kinematics import LinkPoses
from collision_sensing.core.localize import default_wrench_cov, localize

from .test_localize import paper_arm, random_contacts, true_joint_torques, two_link_case

N = 20_000
TWO_SIGMA_P = 0.9545


def _trials(cov_scale: float, torque_sigma: float, seed: int = 5):
    arm = paper_arm()
    poses, link, c, p, _, _, _ = random_contacts(arm, N, seed=seed, max_incidence_deg=60.0)
    p = p / np.linalg.norm(p, axis=1, keepdims=True) * 100.0
    rng = np.random.default_rng(seed + 1)
    cov = default_wrench_cov() * cov_scale**2
    w = np.concatenate([p, np.cross(c, p)], axis=1)
    w = w + rng.standard_normal(w.shape) @ np.linalg.cholesky(cov).T
    tq = true_joint_torques(arm, poses, c, p, link)
    tq = tq + rng.standard_normal(tq.shape) * torque_sigma
    est = localize(arm, poses, w, cov=cov, joint_torque=tq, torque_cov=np.eye(3) * torque_sigma**2)
    return est, link, c, p


@pytest.fixture(scope="module")
def default_noise():
    return _trials(1.0, 0.05)


def test_point_and_direction_sigmas_cover_95_percent(default_noise):
    est, link, c, p = default_noise
    ok = (est.link == link) & ~est.ambiguous
    assert ok.mean() > 0.99
    err_mm = np.linalg.norm(est.point - c, axis=1)[ok] * 1000.0
    fd = est.force / np.linalg.norm(est.force, axis=1, keepdims=True)
    cosang = (fd * p).sum(1) / np.linalg.norm(p, axis=1)
    ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))[ok]
    for err, sig in ((err_mm, est.point_std_mm[ok]), (ang, est.direction_std_deg[ok])):
        cover = np.mean(err <= 2.0 * sig)
        assert 0.945 <= cover <= 0.965, cover
        # the band is sharp enough to see a 10 % scale error either way
        assert np.mean(err <= 2.0 * 0.9 * sig) < 0.945
        assert np.mean(err <= 2.0 * 1.1 * sig) > 0.965


@pytest.mark.parametrize(
    ("cov_scale", "torque_sigma"),
    [(1.0, 0.05), (20.0, 0.05)],
    ids=["default-sensor", "noisy-sensor"],
)
def test_torque_chi2_of_the_true_link_is_chi2_with_3_dof(cov_scale, torque_sigma, default_noise):
    """With the noisy sensor (sigma 1 N, 0.04 N m) the prediction's covariance G Σ Gᵀ is ~30x the
    torque noise: leaving it out would make the mean ~100 instead of 3."""
    est, link, _, _ = default_noise if cov_scale == 1.0 else _trials(cov_scale, torque_sigma, 7)
    chi = est.candidate_score[np.arange(N), link]
    chi = chi[np.isfinite(chi)]
    assert chi.size > 0.99 * N
    assert np.mean(chi) == pytest.approx(3.0, abs=0.1)
    ks = stats.kstest(chi, stats.chi2(3).cdf)
    assert ks.statistic < 0.015 and ks.pvalue > 1e-3, ks
    # its upper tail, where the margin works: P(chi2_3 > 9) = 2.9 %
    assert np.mean(chi > 9.0) == pytest.approx(stats.chi2(3).sf(9.0), abs=0.005)


def test_fit_residual_is_chi2_with_1_dof(default_noise):
    est, link, _, _ = default_noise
    ok = (est.link == link) & ~est.ambiguous
    r = est.residual[ok]
    # to first order: the surfaces' curvature adds a little (measured mean 1.06, SE 0.01)
    assert np.mean(r) == pytest.approx(1.0, abs=0.1)
    ks = stats.kstest(r, stats.chi2(1).cdf)
    assert ks.statistic < 0.015 and ks.pvalue > 1e-3, ks


def _two_link_trials(cov_scale: float, torque_sigma: float, n: int = 4000):
    """The two-link case (a contact on link 2 whose line enters link 3 first) n times with noise."""
    arm, poses1, c, p, link = two_link_case()
    poses = LinkPoses(np.repeat(poses1.R, n, 0), np.repeat(poses1.p, n, 0))
    rng = np.random.default_rng(3)
    cov = default_wrench_cov() * cov_scale**2
    w0 = np.concatenate([p, np.cross(c, p)], axis=1)
    w = w0 + rng.standard_normal((n, 6)) * np.sqrt(np.diag(cov))
    tq = true_joint_torques(arm, poses1, c, p, link) + rng.standard_normal((n, 3)) * torque_sigma
    est = localize(arm, poses, w, cov=cov, joint_torque=tq, torque_cov=np.eye(3) * torque_sigma**2)
    return arm, est, int(link[0]), arm.link_index("link3")


def test_ambiguous_branch_decided_by_torques():
    """Precise torques: every trial picks link 2, none ambiguous, link 3 rejected by > 9."""
    _, est, l2, l3 = _two_link_trials(1.0, 0.05)
    assert (est.link == l2).all() and not est.ambiguous.any()
    assert (est.candidate_score[:, l3] - est.candidate_score[:, l2] > 9.0).all()


def test_ambiguous_branch_torques_too_noisy_to_decide():
    """Torque noise of 30 N m: both links stay candidates within the margin, every trial is
    ambiguous, and the reported link is the one of smaller chi-square."""
    _, est, l2, l3 = _two_link_trials(1.0, 30.0)
    assert est.ambiguous.all()
    sc = est.candidate_score[:, [l2, l3]]
    assert np.isfinite(sc).all() and (np.abs(sc[:, 0] - sc[:, 1]) < 9.0).all()
    np.testing.assert_array_equal(est.link, np.where(sc[:, 0] <= sc[:, 1], l2, l3))


def test_ambiguous_branch_when_the_wrench_noise_blurs_the_prediction():
    """A very noisy sensor (sigma 7.5 N, 0.3 N m) and precise torques (0.01 N m): the predicted
    torques of each candidate are uncertain, so about half of the trials are honestly ambiguous and
    a confident answer is almost never wrong (measured 48 % ambiguous, 1 of 4000 confidently
    wrong). Without the prediction's covariance in S, the decision would be confident and often
    wrong."""
    _, est, l2, _ = _two_link_trials(150.0, 0.01)
    assert 0.3 <= est.ambiguous.mean() <= 0.7, est.ambiguous.mean()
    assert np.mean((est.link != l2) & ~est.ambiguous) <= 0.002
    chi = est.candidate_score[:, l2]  # NaN where the noisy line missed link 2
    assert np.isfinite(chi).mean() > 0.95
    assert np.nanmean(chi) == pytest.approx(3.0, abs=0.15)
