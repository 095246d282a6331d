import numpy as np
import pytest

from dexroam_train.core import layout
from dexroam_train.eval import smoothness as sm

# Minimum-jerk point-to-point movement x(t) = A (10 tau^3 - 15 tau^4 + 6 tau^5), tau = t / T.
# Its jerk is A / T^3 * 60 (1 - 6 tau + 6 tau^2), so int_0^T jerk^2 dt = 3600 * 0.2 * A^2 / T^5
# = 720 A^2 / T^5: the amplitude-normalized DLJ is exactly 720, LDLJ = -ln 720 = -6.5793, for
# every A and T. Velocity-normalized: v_peak = 1.875 A / T gives DLJ = 720 / 1.875^2 = 204.8.
LDLJ_MIN_JERK = -np.log(720.0)
LDLJ_V_MIN_JERK = -np.log(720.0 / 1.875**2)


def min_jerk(T: float, fs: float, amplitude: float = 0.3) -> np.ndarray:
    tau = np.linspace(0.0, 1.0, int(round(T * fs)) + 1)
    return amplitude * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


@pytest.mark.parametrize("T,amplitude", [(1.0, 0.3), (2.5, 1.7)])
def test_ldlj_of_minimum_jerk_matches_closed_form(T, amplitude):
    # the same value for every duration and amplitude: both forms are dimensionless
    x = min_jerk(T, 1000.0, amplitude)
    assert sm.ldlj(x, 1000.0) == pytest.approx(LDLJ_V_MIN_JERK, abs=0.02)
    assert sm.ldlj(x, 1000.0, kind="velocity") == pytest.approx(LDLJ_V_MIN_JERK, abs=0.02)
    assert sm.ldlj(x, 1000.0, kind="amplitude") == pytest.approx(LDLJ_MIN_JERK, abs=0.02)


def test_sparc_of_minimum_jerk_matches_published_value():
    # Balasubramanian et al. report SPARC of about -1.4 to -1.6 for a minimum-jerk profile
    # (zero padding 4, f_c = 10 Hz, threshold 0.05); here -1.40 at every duration and rate.
    for T, fs in ((1.0, 1000.0), (2.0, 100.0), (3.0, 30.0)):
        value = sm.sparc(min_jerk(T, fs), fs)
        assert -1.6 <= value <= -1.38, (T, fs, value)


def test_gaussian_speed_profile_matches_the_reference_implementation():
    # Balasubramanian's reference code documents, for the speed profile exp(-5 t^2) on
    # t = -1:0.01:1 at 100 Hz, SPARC -1.41403126171 and LDLJ (peak-velocity form) -5.81635741476
    # (duration N dt, jerk = second differences of the velocity, as here).
    t = np.arange(-1.0, 1.0, 0.01)
    speed = np.exp(-5.0 * t**2)
    assert sm.sparc_of_velocity(speed, 100.0) == pytest.approx(-1.41403126171, abs=1e-9)
    assert sm.ldlj_of_velocity(speed, 100.0) == pytest.approx(-5.81635741476, abs=1e-9)
    position = np.cumsum(speed) / 100.0
    assert sm.sparc(position, 100.0) == pytest.approx(-1.414, abs=0.01)
    assert sm.ldlj(position, 100.0) == pytest.approx(-5.816, abs=0.03)


def test_noise_and_submovements_are_less_smooth():
    fs = 100.0
    x = min_jerk(2.0, fs)
    noisy = x + 0.002 * np.random.default_rng(0).standard_normal(len(x))
    # two submovements with a pause between them
    two = np.concatenate([min_jerk(1.0, fs, 0.15), 0.15 + min_jerk(1.0, fs, 0.15)[1:]])
    assert sm.sparc(noisy, fs) < sm.sparc(x, fs)
    assert sm.ldlj(noisy, fs) < sm.ldlj(x, fs)
    assert sm.sparc(two, fs) < sm.sparc(x, fs)
    assert sm.ldlj(two, fs) < sm.ldlj(x, fs)


def test_still_channel_has_no_value_and_is_left_out():
    assert np.isnan(sm.ldlj(np.ones(50), 30.0))
    assert np.isnan(sm.sparc(np.ones(50), 30.0))
    fs = 30.0
    x = min_jerk(3.0, fs)
    channels = np.stack([x, np.zeros_like(x), 2 * x], axis=1)
    ep = sm.episode_smoothness(channels, fs)
    assert ep.channels_used == 2
    assert ep.sparc == pytest.approx(sm.sparc(x, fs))
    assert ep.ldlj == pytest.approx(sm.ldlj(x, fs))


def test_dataset_smoothness_uses_torso_arm_head_channels_and_averages_episodes():
    fs = 30.0
    T = 91
    states = []
    for amp in (0.1, 0.4):
        s = np.zeros((T, layout.STATE_DIM))
        s[:, layout.state_slice("arm_left")][:, 0] = min_jerk(3.0, fs, amp)
        s[:, layout.state_slice("head")][:, 0] = min_jerk(3.0, fs, amp)
        # hands move jerkily but are not part of the protocol
        s[:, layout.state_slice("hand_left")] = np.random.default_rng(0).random((T, 12))
        states.append(s)
    assert sm.smoothness_channels(states[0]).shape == (T, 29)
    res = sm.dataset_smoothness(states, fs)
    assert res["episodes_used"] == 2
    assert res["sparc"] == pytest.approx(sm.sparc(min_jerk(3.0, fs), fs))
    assert res["ldlj"] == pytest.approx(sm.ldlj(min_jerk(3.0, fs), fs))
    table = sm.format_table({"pick": {"human": res, "robot": res}})
    assert "Retargeted Human" in table and "Teleoperated Robot" in table
