import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from scipy.special import gammaln
from scipy.stats import wasserstein_distance

from dexroam_train.eval import distribution as dist


def naive_mmd(x, y, b):
    """Direct V-statistic from the appendix formula (scipy cdist, float64)."""

    def k(a, c):
        return np.exp(-cdist(a, c, "sqeuclidean") / (2 * b))

    v = k(x, x).mean() + k(y, y).mean() - 2 * k(x, y).mean()
    return np.sqrt(max(v, 0.0))


def test_mmd_identical_sets_is_zero():
    x = np.random.default_rng(0).standard_normal((300, 56))
    mmd, b = dist.mmd_rbf(x, x.copy())
    assert mmd < 1e-6  # only rounding of the kernel sums
    assert b == pytest.approx(np.median(pdist(np.concatenate([x, x]), "sqeuclidean")))


@pytest.mark.parametrize("shift", [0.0, 0.3, 1.0])
def test_mmd_matches_direct_computation_on_shifted_gaussians(shift):
    rng = np.random.default_rng(1)
    x = rng.standard_normal((250, 8))
    y = rng.standard_normal((250, 8)) + shift
    b_ref = np.median(pdist(np.concatenate([x, y]), "sqeuclidean"))
    mmd, b = dist.mmd_rbf(x, y)
    assert b == pytest.approx(b_ref, rel=1e-12)
    assert mmd == pytest.approx(naive_mmd(x, y, b_ref), rel=1e-7, abs=1e-9)
    # an explicit bandwidth is used as given
    mmd2, b2 = dist.mmd_rbf(x, y, bandwidth=3.0)
    assert b2 == 3.0 and mmd2 == pytest.approx(naive_mmd(x, y, 3.0), rel=1e-7, abs=1e-9)


def test_mmd_grows_with_shift():
    rng = np.random.default_rng(2)
    x = rng.standard_normal((400, 4))
    vals = [dist.mmd_rbf(x, rng.standard_normal((400, 4)) + s)[0] for s in (0.0, 0.5, 2.0)]
    assert vals[0] < vals[1] < vals[2]


def test_median_bandwidth_exact_on_large_pooled_set():
    # N = 3000 pooled samples: 9M distances, large enough for the bracketed selection path.
    rng = np.random.default_rng(3)
    z = rng.standard_normal((3000, 5)) * np.array([1.0, 2.0, 0.5, 1.0, 3.0])
    assert dist.median_sq_distance(z) == pytest.approx(
        np.median(pdist(z, "sqeuclidean")), rel=1e-12
    )
    # odd number of pairs too (N = 2 mod 4 gives an odd pair count)
    z = z[:2998]
    assert dist.median_sq_distance(z) == pytest.approx(
        np.median(pdist(z, "sqeuclidean")), rel=1e-12
    )


def test_swd_in_1d_equals_w1_between_sorted_samples():
    rng = np.random.default_rng(4)
    x = rng.standard_normal((500, 1))
    y = rng.exponential(size=(500, 1))
    for directions in (np.array([[1.0]]), np.array([[-1.0]])):
        swd = dist.sliced_wasserstein(x, y, directions=directions)
        assert swd == pytest.approx(wasserstein_distance(x[:, 0], y[:, 0]), rel=1e-12)
        assert swd == pytest.approx(np.abs(np.sort(x[:, 0]) - np.sort(y[:, 0])).mean(), rel=1e-12)


def test_swd_of_a_shift_is_mean_abs_projection_of_the_shift():
    rng = np.random.default_rng(5)
    x = rng.standard_normal((1000, 56))
    d = rng.standard_normal(56) * 0.3
    theta = dist.random_directions(56, 128, np.random.default_rng(9))
    assert np.allclose(np.linalg.norm(theta, axis=1), 1.0) and theta.shape == (128, 56)
    # y = x + d: every projected sample moves by <d, theta>, sorted order is kept
    swd = dist.sliced_wasserstein(x, x + d, directions=theta)
    assert swd == pytest.approx(np.abs(theta @ d).mean(), rel=1e-10)
    # over many random directions E|<d, theta>| = |d| Gamma(D/2) / (sqrt(pi) Gamma((D+1)/2))
    many = dist.random_directions(56, 20000, np.random.default_rng(10))
    closed = np.linalg.norm(d) * np.exp(gammaln(28) - gammaln(28.5)) / np.sqrt(np.pi)
    assert np.abs(many @ d).mean() == pytest.approx(closed, rel=0.02)


def test_swd_requires_balanced_sets():
    with pytest.raises(ValueError, match="balanced"):
        dist.sliced_wasserstein(np.zeros((3, 2)), np.zeros((4, 2)))


def test_robust_normalization_against_hand_computation():
    a = np.array(
        [[1.0, 5.0, 0.0], [2.0, 5.0, 10.0], [3.0, 5.0, 20.0], [4.0, 5.0, 30.0], [100.0, 5.0, 40.0]]
    )
    stats = dist.robust_stats(a)
    # column 0: median 3, Q25 2, Q75 4 -> IQR 2; column 1 constant -> floor; column 2: IQR 20
    assert np.allclose(stats.median, [3.0, 5.0, 20.0])
    assert np.allclose(stats.scale, [2.0 / 1.349, 1e-3, 20.0 / 1.349])
    z = stats.normalize(a)
    assert np.allclose(z[:, 0], (a[:, 0] - 3.0) * 1.349 / 2.0)
    assert np.allclose(z[:, 1], 0.0)
    assert z[0, 2] == pytest.approx(-20.0 * 1.349 / 20.0)


def test_sampling_caps_and_balance():
    rng = np.random.default_rng(6)
    eps = [np.full((1000, 3), i, float) for i in range(20)]
    frames = dist.sample_episode_frames(eps, rng)
    assert frames.shape == (4000, 3)  # 20 x 256 = 5120 capped at 4000
    per_ep = np.bincount(frames[:, 0].astype(int), minlength=20)
    assert per_ep.max() <= 256
    short = dist.sample_episode_frames([np.zeros((10, 3)), np.ones((300, 3))], rng)
    assert len(short) == 10 + 256
    a, b = dist.balance([np.zeros((50, 2)), np.ones((20, 2))], rng)
    assert len(a) == len(b) == 20


def test_compare_sources_protocol_is_seeded_and_detects_alignment(tmp_path):
    rng = np.random.default_rng(7)
    robot = [rng.standard_normal((300, 56)) for _ in range(6)]
    human_far = [rng.standard_normal((200, 56)) * 2 + 1.5 for _ in range(8)]
    human_near = [rng.standard_normal((200, 56)) + 0.05 for _ in range(8)]
    far = dist.compare_sources(human_far, robot, "abs", seed=0)
    near = dist.compare_sources(human_near, robot, "aligned", seed=1)
    again = dist.compare_sources(human_near, robot, "aligned", seed=1)
    # same seed, same samples and directions; the kernel sums may run on another thread count
    # (chosen from the load average), which moves the last bits only
    assert near.mmd == pytest.approx(again.mmd, rel=1e-12) and near.swd == pytest.approx(
        again.swd, rel=1e-12
    )
    assert far.n_per_source == near.n_per_source == 1536  # min(6*256, 8*200)
    assert near.mmd < far.mmd and near.swd < far.swd
    assert dist.reduction_percent(far.mmd, near.mmd) > 0
    assert far.pca_human.shape == (1536, 2)
    # the normalized sets have the pooled median ~0 per dimension
    pooled = np.concatenate([near.human, near.robot])
    assert np.allclose(np.median(pooled, axis=0), 0.0, atol=1e-9)
    # another stage's space (raw vs aligned relative): its normalization and kernel as given
    shared = dist.compare_sources(
        human_far, robot, "raw", seed=2, bandwidth=near.bandwidth, stats=near.stats, with_pca=False
    )
    assert shared.stats is near.stats and shared.bandwidth == near.bandwidth
    raw_rows = np.concatenate(human_far)
    back = shared.human * near.stats.scale + near.stats.median  # undo the aligned normalization
    assert np.abs(raw_rows[:, None, :] - back[None, :5, :]).max(axis=2).min(axis=0).max() < 1e-9
    assert shared.mmd == pytest.approx(
        naive_mmd(shared.human, shared.robot, near.bandwidth), rel=1e-7
    )
    png = dist.plot_pca([far, near], tmp_path / "pca.png")
    assert png.stat().st_size > 10_000
    table = dist.format_table([{"task": "t", "stage0": far, "aligned": near}])
    assert "%" in table and "| t |" in table


def test_absolute_actions_from_states_match_action_semantic(make_s1_episode):
    from dexroam_train.core.action_space import ActionSpace, encode_state

    ep = make_s1_episode(np.random.default_rng(8), 12, "human", "pick_chips_can")
    got = ActionSpace().absolute_from_states(
        encode_state(ep), ActionSpace().encode(ep, dtype=np.float32)
    )
    assert np.allclose(got, ActionSpace.parse("absolute").encode(ep, dtype=np.float32), atol=1e-6)
