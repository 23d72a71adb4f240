"""Tests of the task rewards and the trial metrics, against the equations written out by hand."""

import math

import numpy as np
import pytest

from bertctl.core.metrics import energies_j, forward_speed_mps, max_height_gain_m, velocity_ratios
from bertctl.core.rewards import PronkWeights, pronk_reward, trot_reward, wrap_angle_rad
from bertctl.errors import ConfigError

WEIGHTS = PronkWeights(z_velocity=10.0, angular_velocity=1.0, drift=5.0)

# A small synthetic track: uneven sample spacing, a hop, drift, and a yaw crossing +-pi.
TIME = np.array([0.0, 0.1, 0.25, 0.3])
POSITION = np.array(
    [
        [0.00, 0.00, 0.20],
        [0.01, -0.02, 0.23],
        [0.03, 0.01, 0.19],
        [0.02, 0.04, 0.21],
    ]
)
RPY = np.array(
    [
        [0.00, 0.10, 3.10],
        [0.05, -0.20, -3.10],
        [-0.02, 0.30, -3.00],
        [0.01, 0.00, 3.05],
    ]
)


def small_angle(delta: float) -> float:
    """The equivalent angle in (-pi, pi] (atan2, independent of wrap_angle_rad)."""
    return math.atan2(math.sin(delta), math.cos(delta))


def pronk_terms_by_hand(
    time: np.ndarray, position: np.ndarray, rpy: np.ndarray, w: PronkWeights
) -> tuple[float, float, float]:
    """w1 sum |z_dot|, w2 sum (roll_rate^2 + yaw_rate^2), w3 sum drift^2, sample by sample."""
    z_term = angular = drift = 0.0
    for k in range(1, len(time)):
        dt = time[k] - time[k - 1]
        z_term += abs((position[k, 2] - position[k - 1, 2]) / dt)
        roll_rate = small_angle(rpy[k, 0] - rpy[k - 1, 0]) / dt
        yaw_rate = small_angle(rpy[k, 2] - rpy[k - 1, 2]) / dt
        angular += roll_rate**2 + yaw_rate**2
        drift += (position[k, 0] - position[0, 0]) ** 2 + (position[k, 1] - position[0, 1]) ** 2
    return w.z_velocity * z_term, w.angular_velocity * angular, w.drift * drift


def test_pronk_terms_match_hand_computation() -> None:
    """Each named term equals the equation evaluated by hand on a 4-sample track."""
    _, terms = pronk_reward(TIME, POSITION, RPY, WEIGHTS)
    z_term, angular, drift = pronk_terms_by_hand(TIME, POSITION, RPY, WEIGHTS)
    assert terms["z_velocity"] == pytest.approx(z_term, rel=1e-12)
    assert terms["angular_velocity_cost"] == pytest.approx(angular, rel=1e-12)
    assert terms["drift_cost"] == pytest.approx(drift, rel=1e-12)


def test_pronk_total_is_z_term_minus_costs() -> None:
    """total = z term - angular cost - drift cost."""
    total, terms = pronk_reward(TIME, POSITION, RPY, WEIGHTS)
    z_term, angular, drift = pronk_terms_by_hand(TIME, POSITION, RPY, WEIGHTS)
    assert total == pytest.approx(z_term - angular - drift, rel=1e-12)
    assert total == pytest.approx(terms["z_velocity"] - terms["angular_velocity_cost"] - terms["drift_cost"])


def test_pronk_yaw_crossing_pi_is_a_small_rate() -> None:
    """A yaw from 3.1 to -3.1 rad in 0.1 s is a rate of (2 pi - 6.2) / 0.1, not 62 rad/s."""
    time = np.array([0.0, 0.1])
    position = np.zeros((2, 3))
    rpy = np.array([[0.0, 0.0, 3.1], [0.0, 0.0, -3.1]])
    _, terms = pronk_reward(time, position, rpy, PronkWeights(0.0, 1.0, 0.0))
    assert terms["angular_velocity_cost"] == pytest.approx(((2 * math.pi - 6.2) / 0.1) ** 2, rel=1e-9)
    assert terms["angular_velocity_cost"] < 1.0


def test_pronk_ignores_pitch() -> None:
    """Only roll and yaw rates are penalised: changing the pitch track changes nothing."""
    rpy = RPY.copy()
    rpy[:, 1] = [1.0, -1.0, 2.0, -2.0]
    assert pronk_reward(TIME, POSITION, rpy, WEIGHTS) == pronk_reward(TIME, POSITION, RPY, WEIGHTS)


def test_pronk_reward_rewards_hopping_over_standing() -> None:
    """A hop in place scores above standing still; standing still in place scores 0."""
    time = np.linspace(0.0, 1.0, 61)
    still = np.zeros((61, 3))
    hop = still.copy()
    hop[:, 2] = 0.02 * np.abs(np.sin(2 * math.pi * 2 * time))
    rpy = np.zeros((61, 3))
    still_total, _ = pronk_reward(time, still, rpy, WEIGHTS)
    hop_total, _ = pronk_reward(time, hop, rpy, WEIGHTS)
    assert still_total == 0.0
    assert hop_total > still_total


def test_pronk_reward_of_one_sample_is_zero() -> None:
    """Fewer than two samples have no velocities: every term is 0."""
    total, terms = pronk_reward(TIME[:1], POSITION[:1], RPY[:1], WEIGHTS)
    assert total == 0.0
    assert set(terms.values()) == {0.0}


@pytest.mark.parametrize("name", ["z_velocity", "angular_velocity", "drift"])
@pytest.mark.parametrize("value", [-1.0, math.nan, "1"])
def test_pronk_weights_validation(name: str, value: object) -> None:
    """Negative, NaN or non-numeric weights raise ConfigError."""
    values = {"z_velocity": 1.0, "angular_velocity": 1.0, "drift": 1.0, name: value}
    with pytest.raises(ConfigError):
        PronkWeights(**values)


def test_wrap_angle_range_and_periodicity() -> None:
    """wrap(a) lies in [-pi, pi), equals a there, and wrap(a + 2 pi k) = wrap(a)."""
    rng = np.random.default_rng(0)
    angles = rng.uniform(-20.0, 20.0, size=200)
    wrapped = wrap_angle_rad(angles)
    assert np.all((wrapped >= -math.pi) & (wrapped < math.pi))
    np.testing.assert_allclose(np.sin(wrapped), np.sin(angles), atol=1e-12)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    inside = rng.uniform(-3.0, 3.0, size=50)
    np.testing.assert_allclose(wrap_angle_rad(inside), inside, atol=1e-12)
    np.testing.assert_allclose(wrap_angle_rad(inside + 4 * math.pi), inside, atol=1e-12)


def test_wrap_angle_at_pi_crossing() -> None:
    """-6.2 rad (3.1 -> -3.1) wraps to 2 pi - 6.2; pi itself maps to -pi (half-open range)."""
    assert float(wrap_angle_rad(-3.1 - 3.1)) == pytest.approx(2 * math.pi - 6.2, abs=1e-12)
    assert float(wrap_angle_rad(3.1 - -3.1)) == pytest.approx(6.2 - 2 * math.pi, abs=1e-12)
    assert float(wrap_angle_rad(math.pi)) == pytest.approx(-math.pi)


def test_trot_reward_sum_relates_to_forward_speed() -> None:
    """With equal dt, sum(x_dot) * dt = x_end - x_0, i.e. mean x_dot = forward speed."""
    time = np.linspace(0.0, 2.0, 121)
    rng = np.random.default_rng(1)
    position = np.zeros((121, 3))
    position[:, 0] = 0.3 * time + 0.005 * rng.normal(size=121)
    total, terms = trot_reward(time, position)
    dt = time[1] - time[0]
    assert terms["forward_velocity"] == total
    assert total * dt == pytest.approx(position[-1, 0] - position[0, 0], rel=1e-9)
    assert total / (len(time) - 1) == pytest.approx(forward_speed_mps(time, position), rel=1e-9)


def test_trot_reward_ignores_sideways_motion() -> None:
    """Only x counts: moving in y or z changes nothing."""
    time = np.linspace(0.0, 1.0, 11)
    position = np.zeros((11, 3))
    position[:, 0] = 0.2 * time
    moved = position.copy()
    moved[:, 1:] = np.random.default_rng(2).normal(size=(11, 2))
    assert trot_reward(time, moved) == trot_reward(time, position)
    assert trot_reward(time[:1], position[:1])[0] == 0.0


def test_forward_speed_is_delta_x_over_delta_t() -> None:
    """forward_speed = (x_end - x_0) / (t_end - t_0); degenerate tracks give 0."""
    assert forward_speed_mps(TIME, POSITION) == pytest.approx((0.02 - 0.0) / 0.3)
    backwards = POSITION[::-1].copy()
    assert forward_speed_mps(TIME, backwards) == pytest.approx(-0.02 / 0.3)
    assert forward_speed_mps(TIME[:1], POSITION[:1]) == 0.0
    assert forward_speed_mps(np.zeros(4), POSITION) == 0.0


def test_max_height_gain() -> None:
    """Highest z minus starting z; a track that only sinks gains 0."""
    assert max_height_gain_m(POSITION) == pytest.approx(0.23 - 0.20)
    sinking = POSITION.copy()
    sinking[:, 2] = [0.2, 0.18, 0.15, 0.1]
    assert max_height_gain_m(sinking) == 0.0


def test_velocity_ratios_nan_where_motor_never_moved() -> None:
    """R = peak joint / peak motor velocity, NaN where the motor's peak is (about) zero."""
    joint = np.array([0.5, 1.0, 2.0, 3.0, 0.0])
    motor = np.array([1.0, 0.0, 1e-9, 2.0, 4.0])
    ratios = velocity_ratios(joint, motor)
    np.testing.assert_allclose(ratios[[0, 3, 4]], [0.5, 1.5, 0.0])
    assert np.isnan(ratios[1]) and np.isnan(ratios[2])


def test_spring_energy_is_tau_squared_over_2k() -> None:
    """Spring energy at each sample = sum over the 8 joints of tau^2 / (2 k)."""
    rng = np.random.default_rng(3)
    n, k = 5, 2.75
    tau = rng.normal(size=(n, 8))
    energy = energies_j(np.linspace(0, 1, n), np.zeros(n), tau, k, 1.0, np.zeros((n, 3)))
    expected = [sum(tau[i, j] ** 2 / (2 * k) for j in range(8)) for i in range(n)]
    np.testing.assert_allclose(energy["spring_potential_j"], expected, rtol=1e-12)


def test_spring_energy_zero_without_stiffness() -> None:
    """stiffness None gives zero spring energy whatever the torques."""
    n = 4
    tau = np.ones((n, 8))
    energy = energies_j(np.linspace(0, 1, n), np.zeros(n), tau, None, 1.0, np.zeros((n, 3)))
    np.testing.assert_array_equal(energy["spring_potential_j"], np.zeros(n))


def test_gravitational_energy_relative_to_start() -> None:
    """E_g = m g (h - h_0): zero at the start, m g dh later."""
    mass = 2.5
    height = np.array([0.20, 0.25, 0.18])
    energy = energies_j(np.array([0.0, 0.1, 0.2]), height, np.zeros((3, 8)), 2.75, mass, np.zeros((3, 3)))
    assert energy["gravitational_j"][0] == 0.0
    np.testing.assert_allclose(energy["gravitational_j"], mass * 9.81 * (height - 0.20), rtol=1e-3)


def test_kinetic_energy_of_constant_velocity_track() -> None:
    """A trunk moving at constant velocity v has 0.5 m |v|^2 at every sample."""
    mass = 2.5
    v = np.array([0.3, -0.1, 0.05])
    time = np.linspace(0.0, 1.0, 7)
    position = np.array([0.1, 0.2, 0.3]) + time[:, None] * v
    energy = energies_j(time, position[:, 2], np.zeros((7, 8)), 2.75, mass, position)
    np.testing.assert_allclose(energy["kinetic_j"], 0.5 * mass * float(v @ v), rtol=1e-9)


def test_kinetic_energy_zero_for_single_sample() -> None:
    """One sample has no velocity, so no kinetic energy."""
    energy = energies_j(np.array([0.0]), np.array([0.2]), np.zeros((1, 8)), 2.75, 2.5, np.zeros((1, 3)))
    np.testing.assert_array_equal(energy["kinetic_j"], [0.0])


# -- the authors' RL rewards (custom_envs, CPGBertEnv.compute_reward), per policy step ------------
def test_the_angular_cost_is_the_squared_mean_of_roll_and_yaw_rates_over_35_deg_per_s() -> None:
    """c_ang = (mean(|w_roll|, |w_yaw|) / 35 deg/s)^2; the pitch rate is not penalised."""
    from bertctl.core.rewards import angular_velocity_cost

    w_max = math.radians(35.0)
    assert angular_velocity_cost(np.array([0.3, 9.0, -0.5])) == pytest.approx(((0.3 + 0.5) / 2 / w_max) ** 2)
    assert angular_velocity_cost(np.array([0.0, 5.0, 0.0])) == 0.0
    assert angular_velocity_cost(np.array([w_max, 0.0, -w_max])) == pytest.approx(1.0)


def test_the_speed_task_rewards_20_per_metre_less_the_angular_cost() -> None:
    from bertctl.core.rewards import speed_task_reward

    w_max = math.radians(35.0)
    gyro = np.array([0.5 * w_max, 2.0, 0.5 * w_max])  # c_ang = 0.25
    total, terms = speed_task_reward(0.012, gyro, terminal=False)
    assert terms == pytest.approx({"distance": 0.24, "angular_velocity": -0.0025})
    assert total == pytest.approx(0.24 - 0.0025)
    backwards, _ = speed_task_reward(-0.01, np.zeros(3), terminal=False)
    assert backwards == pytest.approx(-0.2)


def test_the_speed_task_pays_no_distance_on_a_terminal_step() -> None:
    """A fall's last step earns nothing for its distance ("to avoid encouraging aggressive
    behavior"), but its angular cost still counts."""
    from bertctl.core.rewards import speed_task_reward

    gyro = np.array([1.0, 0.0, 0.0])
    total, terms = speed_task_reward(0.05, gyro, terminal=True)
    assert terms["distance"] == 0.0 and terms["angular_velocity"] < 0
    assert total == terms["angular_velocity"] == speed_task_reward(0.0, gyro, terminal=False)[0]


def test_the_balance_task_by_hand() -> None:
    """r = (1 - c_ang) + (0.2 - 5 sqrt(dx^2 + dy^2) / 2.5 cm) + |dz / dt| / 0.1 m/s."""
    from bertctl.core.rewards import balance_task_reward

    w_max = math.radians(35.0)
    displacement = np.array([0.003, -0.004, -0.01])  # 5 mm sideways drift, 1 cm down
    total, terms = balance_task_reward(displacement, 1 / 30, np.array([0.0, 3.0, w_max]))
    assert terms["angular_velocity"] == pytest.approx(1 - 0.25)
    assert terms["drift"] == pytest.approx(0.2 - 5 * 0.005 / 0.025)
    assert terms["z_velocity"] == pytest.approx(0.01 * 30 / 0.1)  # 0.3 m/s over 0.1 m/s
    assert total == pytest.approx(sum(terms.values()))
    still, terms = balance_task_reward(np.zeros(3), 0.0, np.zeros(3))  # no new tracking sample
    assert terms == {"angular_velocity": 1.0, "drift": pytest.approx(0.2), "z_velocity": 0.0}
    assert still == pytest.approx(1.2)
