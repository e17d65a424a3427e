"""Data association with unknown correspondences (lesson 3's reference)."""

from dataclasses import replace

import numpy as np
import pytest

from sim.geometry import range_bearing
from sim.metrics import association_metrics, ate, map_error
from sim.synthetic import SyntheticWorld, simulate
from solutions.association import (
    NEW,
    AssociationConfig,
    ExistenceConfig,
    associate,
    association_log_likelihoods,
    association_log_weight,
    candidate_landmarks,
    chi2_gate,
    sample_association,
    update_existence,
)
from solutions.fastslam import FastSLAM, FastSLAMConfig, run_fastslam
from solutions.lesson3 import run_filter

Q = np.diag([0.1**2, 0.02**2])


def one_particle_map(landmarks, sigma=0.05):
    mu = np.asarray(landmarks, float)[None]
    Sigma = np.tile(np.eye(2) * sigma**2, (1, len(landmarks), 1, 1))
    return np.zeros((1, 3)), mu, Sigma, np.ones((1, len(landmarks)), dtype=bool)


def test_a_measurement_between_two_landmarks_goes_to_the_nearer_in_mahalanobis_terms():
    pose, mu, Sigma, valid = one_particle_map([[5.0, -0.3], [5.0, 0.3]])
    z = range_bearing(pose[0], [[5.0, 0.08]])  # closer to the upper landmark
    ll, _ = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=9.21)
    assert np.argmax(ll[0, 0]) == 1
    assert associate(ll, new_log_likelihood=-8.0)[0, 0] == 1


def test_a_measurement_far_from_all_landmarks_starts_a_new_one():
    pose, mu, Sigma, valid = one_particle_map([[5.0, -0.3], [5.0, 0.3]])
    z = range_bearing(pose[0], [[2.0, 3.0]])
    ll, _ = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=9.21)
    assert np.all(np.isneginf(ll))  # gated out
    assert associate(ll, -8.0)[0, 0] == NEW


def test_the_new_landmark_threshold_decides_just_outside_the_likely_region():
    pose, mu, Sigma, valid = one_particle_map([[5.0, 0.0]])
    z = range_bearing(pose[0], [[5.25, 0.0]])  # 2.5 sigma in range
    ll, _ = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=100.0)
    assert associate(ll, new_log_likelihood=ll[0, 0, 0] - 1)[0, 0] == 0
    assert associate(ll, new_log_likelihood=ll[0, 0, 0] + 1)[0, 0] == NEW


def test_mutual_exclusion_gives_each_landmark_at_most_one_observation():
    pose, mu, Sigma, valid = one_particle_map([[5.0, -0.4], [5.0, 0.4]])
    # both observations are nearest to landmark 1, the first one clearly so
    z = range_bearing(pose[0], [[5.0, 0.38], [5.0, 0.15]])
    ll, _ = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=1e6)
    independent = associate(ll, -1e3, mutual_exclusion=False)
    assert list(independent[0]) == [1, 1]
    joint = associate(ll, -1e3, mutual_exclusion=True)
    assert joint[0, 0] == 1 and joint[0, 1] in (0, NEW)


def test_sampled_association_draws_in_proportion_to_the_likelihoods():
    M = 40_000
    ll = np.tile(np.array([[[-1.0, -2.0, -np.inf]]]), (M, 1, 1))  # two landmarks and a gated-out one
    choice = sample_association(ll, -3.0, np.random.default_rng(0))
    p = np.exp([-1.0, -2.0, -3.0]) / np.exp([-1.0, -2.0, -3.0]).sum()
    freq = np.array([np.mean(choice == 0), np.mean(choice == 1), np.mean(choice == NEW)])
    assert np.all(np.abs(freq - p) <= 4 * np.sqrt(p * (1 - p) / M)), (freq, p)  # four standard errors
    assert not np.any(choice == 2)  # never the impossible pairing


def test_sampled_association_keeps_mutual_exclusion():
    # Two sightings just either side of landmark 1 (bearing 0.08 rad): a close call over who gets it.
    pose, mu, Sigma, valid = one_particle_map([[5.0, -0.4], [5.0, 0.4]])
    z = np.array([[5.0, 0.07], [5.0, 0.09]])
    ll, _ = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=9.21)  # landmark 0 is out of the gate
    choice = sample_association(np.repeat(ll, 2000, axis=0), -8.0, np.random.default_rng(1))
    assert not np.any((choice[:, 0] == 1) & (choice[:, 1] == 1))  # never both on one landmark
    assert 0.2 < np.mean(choice[:, 0] == 1) < 0.8  # each sighting wins it in many particles


def test_the_weight_of_a_sampled_association_marginalises_the_choice():
    ll = np.array([[[-1.0, -2.0], [-np.inf, -np.inf]], [[-5.0, -np.inf], [-0.5, -4.0]]])  # (M=2, K=2, C=2)
    w = association_log_weight(ll, -3.0)
    lse = lambda v: np.log(np.sum(np.exp(v)))  # noqa: E731
    expected = [lse([-1, -2, -3]) + lse([-3]), lse([-5, -3]) + lse([-0.5, -4, -3])]
    np.testing.assert_allclose(w, expected)


def test_sampled_association_runs_in_the_filter_and_is_seeded():
    log = simulate(SyntheticWorld(n_steps=150), rng=4)
    cfg = FastSLAMConfig(20, association="ml")
    cfg = replace(cfg, da=replace(cfg.da, sample=True))
    a, b = run_fastslam(log, cfg, rng=3), run_fastslam(log, cfg, rng=3)
    np.testing.assert_array_equal(a.path, b.path)
    runs = [a] + [run_fastslam(log, cfg, rng=seed) for seed in range(3)]
    assert all(association_metrics(log.obs_id, r.obs_slot).correct > 0.95 for r in runs)
    # The path of a single run is a matter of luck with sampled decisions (from 0.1 m to the dead reckoning's
    # error on this log): on average it is better than dead reckoning.
    errors = [ate(r.path, log.truth).rmse_xy for r in runs]
    assert np.mean(errors) < ate(log.dead_reckoning(), log.truth).rmse_xy, errors


def test_candidates_are_the_landmarks_near_each_particle():
    pose = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    mu = np.array([[[1.0, 0.0], [9.0, 0.0], [20.0, 0.0]]] * 2)
    exists = np.array([[True, True, True], [True, False, True]])
    cand = candidate_landmarks(pose, mu, exists, max_distance=5.0)
    assert sorted(cand[0][cand[0] >= 0]) == [0] and sorted(cand[1][cand[1] >= 0]) == []
    cand = candidate_landmarks(pose, mu, exists, max_distance=10.5)
    assert sorted(cand[0][cand[0] >= 0]) == [0, 1] and sorted(cand[1][cand[1] >= 0]) == [0, 2]


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_clutter_created_landmarks_are_removed_while_real_ones_stay(variant):
    rng = np.random.default_rng(0)
    f = FastSLAM(FastSLAMConfig(5, variant, association="ml"), [0, 0, 0], np.zeros(4), Q, rng, max_range=10.0, fov=np.pi)
    real = np.array([[4.0, 1.0], [6.0, -2.0]])
    for k in range(12):
        z = range_bearing(np.zeros(3), real) + rng.normal(0, [0.1, 0.02], (2, 2))
        if k == 3:
            z = np.vstack([z, range_bearing(np.zeros(3), [[5.0, 3.0]])])  # one clutter detection
        f.step([0, 0, 0], z, [-1] * len(z))
        if k == 3:
            assert f.map.exists.sum(axis=1).min() == 3
    for i in range(5):
        _, mu, _ = f.landmarks(i)
        assert len(mu) == 2 and np.allclose(np.sort(mu[:, 0]), [4.0, 6.0], atol=0.2)
    assert f.map.exists.sum(axis=1).max() == 2  # the clutter landmark is gone from every particle


def _post_and_clutter(margin, clutter_y):
    """One particle: a confirmed, tight landmark at (6, 0) and a tentative, wide one from clutter at (6, clutter_y)."""
    cfg = FastSLAMConfig(1, association="ml")
    f = FastSLAM(replace(cfg, da=replace(cfg.da, confirmed_margin=margin)), [0, 0, 0], np.zeros(4), Q,
                 np.random.default_rng(0), max_range=10.0, fov=np.pi)
    for _ in range(30):
        f.step([0, 0, 0], range_bearing(np.zeros(3), [[6.0, 0.0]]), [-1])
    f.step([0, 0, 0], range_bearing(np.zeros(3), [[6.0, 0.0], [6.0, clutter_y]]), [-1, -1])
    post, clutter = f.last_slots[0]
    ex = f.config.existence
    assert f.map.gather_odds(np.array([[post, clutter]]))[0].tolist() == [ex.max_odds, ex.hit]  # confirmed, tentative
    return f, post, clutter


@pytest.mark.parametrize("margin", [None, 5.0])
def test_confirmed_landmarks_are_associated_before_tentative_ones(margin):
    # A sighting 0.25 m beside the post, 0.1 m from the clutter landmark: within the post's gate, but the wide
    # tentative landmark explains it better. In one round it takes it and grows into a copy of the post;
    # confirmed first, the post keeps it.
    f, post, clutter = _post_and_clutter(margin, 0.35)
    f.step([0, 0, 0], range_bearing(np.zeros(3), [[6.0, 0.25]]), [-1])
    assert f.last_slots[0, 0] == (clutter if margin is None else post)
    # A sighting right at a tentative landmark that the post explains far worse (beyond the margin) stays with it:
    # a newly found post next to a confirmed one gets its own sightings.
    f, post, clutter = _post_and_clutter(5.0, 0.45)
    f.step([0, 0, 0], range_bearing(np.zeros(3), [[6.0, 0.45]]), [-1])
    assert f.last_slots[0, 0] == clutter


def test_association_settings_are_checked():
    assert AssociationConfig().confirmed_margin == 5.0  # confirmed first is the reference's default
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="confirmed_margin"):
            AssociationConfig(confirmed_margin=bad)
    with pytest.raises(ValueError, match="new_gate"):
        AssociationConfig(new_gate=1.0)
    with pytest.raises(ValueError, match="gate must be positive"):
        AssociationConfig(gate=0.0)
    for kw in ({"confirm": 7.0, "max_odds": 6.0}, {"confirm": 0.0}, {"remove_below": 1.5, "confirm": 2.0}):
        with pytest.raises(ValueError, match="remove_below < hit and remove_below < confirm <= max_odds"):
            ExistenceConfig(**kw)
    with pytest.raises(ValueError, match="miss not positive"):
        ExistenceConfig(miss=0.1)
    ExistenceConfig(miss=0.0)  # no evidence from misses: landmarks are never removed
    with pytest.raises(ValueError, match="range_fraction"):
        ExistenceConfig(range_fraction=0.0)


def test_the_gate_is_the_chi_square_quantile():
    from scipy.stats import chi2

    for p in (0.95, 0.99, 0.999):
        assert chi2_gate(p) == pytest.approx(chi2.ppf(p, 2), rel=1e-12)
    assert AssociationConfig().gate == chi2_gate(0.999)


def test_the_likelihoods_of_candidates_are_those_of_the_whole_map():
    # The kit's filter passes each particle's candidate landmarks (padded, in its own order), the lesson the whole
    # map: every pairing gets the same log-likelihood and distance either way.
    rng = np.random.default_rng(0)
    M, N, K = 6, 9, 4
    pose = np.column_stack([rng.normal(0, 1, (M, 2)), rng.uniform(-3, 3, M)])
    mu = rng.uniform(-8, 8, (M, N, 2))
    A = rng.normal(0, 0.3, (M, N, 2, 2))
    Sigma = A @ np.swapaxes(A, -1, -2) + 0.01 * np.eye(2)
    exists = rng.random((M, N)) < 0.7
    z = np.column_stack([rng.uniform(1, 8, K), rng.uniform(-3.1, 3.1, K)])
    ll, d2 = association_log_likelihoods(pose, mu, Sigma, exists, z, Q, 1e3)
    cand = candidate_landmarks(pose, mu, exists, 6.0)
    valid = cand >= 0
    rows = np.arange(M)[:, None]
    c0 = np.where(valid, cand, 0)
    ll_c, d2_c = association_log_likelihoods(pose, mu[rows, c0], Sigma[rows, c0], valid, z, Q, 1e3)
    for m in range(M):
        cols = cand[m][valid[m]]
        np.testing.assert_array_equal(ll_c[m][:, valid[m]], ll[m][:, cols])
        np.testing.assert_array_equal(d2_c[m][:, valid[m]], d2[m][:, cols])
        assert np.all(np.isneginf(ll_c[m][:, ~valid[m]])) and np.all(np.isposinf(d2_c[m][:, ~valid[m]]))
    # No pose uncertainty is the same as none given (FastSLAM 2.0's variant against lesson 3's).
    ll_0, d2_0 = association_log_likelihoods(pose, mu, Sigma, exists, z, Q, 1e3, pose_cov=np.zeros((M, 3, 3)))
    np.testing.assert_allclose(ll_0, ll, rtol=1e-12)
    np.testing.assert_allclose(d2_0, d2, rtol=1e-12)


def test_existence_hits_misses_and_removal():
    ex = ExistenceConfig()
    pose = np.zeros((1, 3))
    # 0: observed (at the cap), 1: in view and missed, 2: behind, 3: beyond the view range, 4: missed and removed
    mu = np.array([[[3.0, 0.0], [4.0, 1.0], [-3.0, 0.0], [9.5, 0.0], [5.0, -1.0]]])
    exists = np.ones((1, 5), bool)
    odds = np.array([[ex.max_odds, 2.0, 2.0, 2.0, 0.1]])
    observed = np.array([[True, False, False, False, False]])
    out, keep = update_existence(pose, mu, exists, odds, observed, 9.0, np.pi, ex.hit, ex.miss, ex.remove_below,
                                 ex.max_odds)
    np.testing.assert_allclose(out[0], [ex.max_odds, 2.0 + ex.miss, 2.0, 2.0, 0.0])
    assert keep[0].tolist() == [True, True, True, True, False]
    assert odds[0, 1] == 2.0  # inputs unchanged


@pytest.mark.parametrize("world", [dict(n_landmarks=25, n_steps=300), dict(n_steps=200)])
def test_lesson3s_filter_is_the_kits_filter_in_one_round_with_every_pairing_weighed(world):
    # The lesson's filter (plain arrays, the whole map, free slots reused) and the kit's (candidate landmarks, a map
    # backend, slots appended) with the lesson's variant of the settings: the same estimate, draw for draw.
    log = simulate(SyntheticWorld(**world), rng=5)
    da, ex = AssociationConfig(confirmed_margin=None), ExistenceConfig(weigh_tentative=True)
    est, n_eff, _, assoc = run_filter(log, 20, np.random.default_rng(3), da, ex)
    res = run_fastslam(log, FastSLAMConfig(20, association="ml", da=da, existence=ex), rng=3)
    np.testing.assert_array_equal(est, res.mean)
    np.testing.assert_array_equal(n_eff, res.n_eff)
    best = int(np.argmax(res.log_w[-1]))
    np.testing.assert_array_equal(association_metrics(log.obs_id, assoc[best]).correct,
                                  association_metrics(log.obs_id, res.obs_slot).correct)


@pytest.mark.parametrize("weigh_tentative", [False, True])
def test_a_sighting_that_a_tentative_landmark_explains_weighs_like_a_new_landmark(weigh_tentative):
    f, post, clutter = _post_and_clutter(None, 0.45)
    f.config = replace(f.config, existence=replace(f.config.existence, weigh_tentative=weigh_tentative))
    z = range_bearing(np.zeros(3), [[6.0, 0.45]])  # right at the tentative landmark, far from the post
    factor = f._update_unknown(np.zeros(3), z)
    assert f.last_slots[0, 0] == clutter
    p0 = f.config.da.new_log_likelihood
    if weigh_tentative:
        assert factor[0] > p0 + 1.0  # its likelihood: it explains the sighting well
    else:
        assert factor[0] == pytest.approx(p0)


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_the_tree_backend_gives_the_same_estimate_with_unknown_association(variant):
    log = simulate(SyntheticWorld(n_steps=200), rng=4)
    a = run_fastslam(log, FastSLAMConfig(20, variant, association="ml"), rng=1)
    b = run_fastslam(log, FastSLAMConfig(20, variant, association="ml", map_backend="tree"), rng=1)
    np.testing.assert_array_equal(a.path, b.path)
    np.testing.assert_array_equal(a.landmark_mu, b.landmark_mu)


@pytest.fixture(scope="module")
def ambiguous_log():
    from sim.record import record
    from sim.scenario import load_scenario

    return record(load_scenario("ambiguous"), seed=0, duration=90.0)


@pytest.mark.parametrize("variant, mean_correct, runs", [("1.0", 0.82, 8), ("2.0", 0.90, 4)])
def test_association_on_the_ambiguous_world(ambiguous_log, variant, mean_correct, runs):
    # The 90 s log ends just after the first return to the start, where the loop must close. Whether it does
    # depends on the drift the filter happens to have there: on this log a run either closes it (0.95-0.99
    # correct) or does not (about 0.78), about half of them each (benchmarks/bench_association.py measures the
    # rate over 80 runs). So this asserts over several filter seeds at the benchmark's M=100: never many wrong
    # pairings, accurate on average, and two runs at least with the loop closed and the map right. Measured:
    # FastSLAM 1.0 over eight seeds 0.908 correct on average, 5 of 8 closed; 2.0, whose particles pair the
    # scan with the pose's uncertainty in the likelihoods and steer their proposal by it, over four seeds (it
    # costs 1.4 times as much) 0.988 and 3 of 4 closed (over eight 0.955 and 4 of 8; two more associate 0.99
    # correctly but end with three landmarks over a metre from any post).
    log = ambiguous_log
    assert np.mean(log.obs_id < 0) > 0.1, "the ambiguous world must have clutter"
    seen = np.unique(log.obs_id[log.obs_id >= 0])
    truth_xy = log.landmark_xy[np.isin(log.landmark_id, seen)]
    correct, closed = [], 0
    for seed in range(runs):
        known = run_fastslam(log, FastSLAMConfig(100, variant), rng=seed)
        ml = run_fastslam(log, FastSLAMConfig(100, variant, association="ml"), rng=seed)
        am = association_metrics(log.obs_id, ml.obs_slot)
        assert am.wrong < 0.08
        correct.append(am.correct)
        e_known, e_ml = ate(known.path, log.truth).rmse_xy, ate(ml.path, log.truth).rmse_xy
        me = map_error(ml.landmark_mu, truth_xy, max_distance=1.0)
        closed += (am.correct > 0.9 and e_ml < 2 * e_known + 0.15
                   and me.n_matched >= 0.9 * len(seen) and me.n_spurious <= 0.2 * len(seen))
    assert np.mean(correct) > mean_correct, correct
    assert closed >= 2, correct


def test_association_metrics_on_hand_made_cases():
    true = np.array([0, 0, 0, 1, 1, 1, 2, 2, -1, -1])
    slot = np.array([5, 5, 5, 6, 6, 7, 5, 8, 9, 6])
    am = association_metrics(true, slot)
    # landmark 0 -> slot 5 (primary); 1 -> slot 6 (primary), one obs in duplicate slot 7;
    # 2 -> one obs wrongly in slot 5, one in slot 8 (its primary); clutter: one absorbed by slot 6
    assert am.n_observations == 8
    assert am.correct == pytest.approx(6 / 8)
    assert am.false_new == pytest.approx(1 / 8)
    assert am.wrong == pytest.approx(1 / 8)
    assert am.n_duplicates == 1 and am.n_merged == 1
    assert am.clutter_absorbed == pytest.approx(0.5)


def test_the_pose_uncertainty_widens_the_association_likelihood():
    # FastSLAM 2.0 associates before it draws the pose: S = H_x P H_x^T + H_m Sigma H_m^T + Q at the motion mean.
    pose, mu, Sigma, valid = one_particle_map([[5.0, 0.0]])
    P = np.diag([0.05, 0.02, 0.01])[None]
    z = range_bearing(pose[0], [[5.3, 0.5]])
    ll, d2 = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=np.inf, pose_cov=P)

    def h(x, m):  # range and bearing of landmark m from pose x
        return range_bearing(x, m[None])[0]

    eps = 1e-6
    x0, m0 = pose[0], mu[0, 0]
    H_x = np.stack([(h(x0 + eps * e, m0) - h(x0 - eps * e, m0)) / (2 * eps) for e in np.eye(3)], axis=1)
    H_m = np.stack([(h(x0, m0 + eps * e) - h(x0, m0 - eps * e)) / (2 * eps) for e in np.eye(2)], axis=1)
    S = H_x @ P[0] @ H_x.T + H_m @ Sigma[0, 0] @ H_m.T + Q
    nu = z[0] - h(x0, m0)
    expected_d2 = nu @ np.linalg.solve(S, nu)
    assert d2[0, 0, 0] == pytest.approx(expected_d2, rel=1e-6)
    assert ll[0, 0, 0] == pytest.approx(-0.5 * expected_d2 - 0.5 * np.log(np.linalg.det(2 * np.pi * S)), rel=1e-6)
    _, d2_known = association_log_likelihoods(pose, mu, Sigma, valid, z, Q, gate=np.inf)
    assert d2_known[0, 0, 0] > 10 * d2[0, 0, 0]  # without the pose term the same sighting is far out of any gate


@pytest.mark.parametrize("variant", ["1.0", "2.0"])
def test_unambiguous_unknown_association_gives_the_known_association_estimate(variant):
    # Landmarks metres apart, no clutter, no existence estimate, less than a lap (no loop to close), and a
    # wide gate with a new-landmark threshold below any pairing within it: every particle then pairs every
    # sighting as the ids would (the default threshold lets a particle map a landmark it has seen twice anew),
    # so only the association code differs, and the estimate must be the same, draw for draw.
    log = simulate(SyntheticWorld(n_steps=140), rng=2)
    da = AssociationConfig(gate=100.0, new_log_likelihood=-60.0)
    known = run_fastslam(log, FastSLAMConfig(10, variant), rng=3)
    ml = run_fastslam(log, FastSLAMConfig(10, variant, association="ml", existence=None, da=da), rng=3)
    assert association_metrics(log.obs_id, ml.obs_slot).correct == 1.0
    np.testing.assert_allclose(ml.path, known.path, atol=1e-9)
    np.testing.assert_allclose(np.sort(ml.landmark_mu, axis=0), np.sort(known.landmark_mu, axis=0), atol=1e-9)
