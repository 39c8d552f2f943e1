"""core/scaling.py: the factor schedule and the scaled derivatives against references."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from orientation_planner import build_trajectory
from orientation_planner.core.scaling import (check_factor, scale_sample, smoothstep,
                                              smoothstep_integral, smoothstep_rate,
                                              SpeedSchedule)
from orientation_planner.core.timing import NS
from orientation_planner.core.waypoints import WaypointRequest
from orientation_planner.errors import PlanningError

BASE = 1_700_000_000 * NS       # a node clock instant, ns
MS = 1_000_000


def schedule_of(changes, start=1.0, ramp_s=0.5):
    """Return the schedule of (ms after BASE, target) changes, each ramp from its instant."""
    schedule = SpeedSchedule.start(start, BASE)
    for at_ms, target in changes:
        schedule = schedule.retarget(target, BASE + at_ms * MS, ramp_s)
    return schedule


def test_smoothstep_pieces_are_integral_and_derivative_of_each_other():
    u = np.linspace(-0.5, 1.5, 2001)
    h = 1e-6
    assert np.allclose((smoothstep(u + h) - smoothstep(u - h)) / (2 * h), smoothstep_rate(u),
                       atol=1e-6)
    for v in (0.3, 0.8, 1.0, 1.4):
        assert smoothstep_integral(np.array(v)) == pytest.approx(
            quad(lambda x: smoothstep(np.array(x)), 0.0, v, points=[1.0])[0], abs=1e-12)
    assert smoothstep(np.array([0.0, 1.0])).tolist() == [0.0, 1.0]


def test_a_ramp_takes_its_share_of_the_full_ramp_and_ends_at_its_target():
    schedule = schedule_of([(0, 0.5)], ramp_s=0.5)          # 1 -> 0.5: 0.25 s
    assert schedule.ramps[0].duration_ns == 250 * MS
    at = schedule.at([BASE, BASE + 125 * MS, BASE + 250 * MS, BASE + 10 * NS])
    assert at.factor[0] == 1.0 and at.factor[1] == pytest.approx(0.75)
    assert at.factor[2:].tolist() == [0.5, 0.5] and at.rate[2:].tolist() == [0.0, 0.0]
    assert at.rate[0] == 0.0


def test_tau_is_the_integral_of_the_factor_and_the_factor_that_of_its_rate():
    schedule = schedule_of([(0, 0.5), (100, 0.0), (180, 1.0), (900, 0.2)], ramp_s=0.4)
    stamps = BASE + np.arange(0, 2 * NS, MS // 2, dtype=np.int64)
    at = schedule.at(stamps)
    tau = schedule.tau(stamps)
    dt = (stamps[1] - stamps[0]) / NS
    # trapezoid sum of f on a fine grid against the closed form of tau
    trapezoid = np.concatenate([[0.0], np.cumsum(0.5 * (at.factor[1:] + at.factor[:-1]) * dt)])
    assert np.allclose(tau - tau[0], trapezoid, atol=1e-7)
    central = (at.factor[2:] - at.factor[:-2]) / (2 * dt)
    assert np.allclose(central, at.rate[1:-1], atol=1e-3 * np.abs(at.rate).max())


def test_the_factor_and_its_rate_are_continuous_at_every_ramp_start_even_mid_ramp():
    changes = [(0, 0.3), (100, 1.0), (130, 0.0), (400, 0.6)]    # each starts mid-ramp
    schedule = schedule_of(changes, ramp_s=0.5)
    eps = 1000              # 1 us
    rate_scale = np.abs(schedule.at(BASE + np.arange(0, NS, MS)).rate).max()
    for at_ms, _ in changes:
        t = BASE + at_ms * MS
        around = schedule.at([t - eps, t, t + eps])
        assert np.ptp(around.factor) < 1e-5
        assert np.ptp(around.rate) < 1e-3 * rate_scale        # no step in f_dot: accel is


@pytest.mark.parametrize('seed', range(5))
def test_the_factor_stays_in_0_1_whatever_the_targets_and_their_timing(seed):
    rng = np.random.default_rng(seed)
    changes = sorted(zip(rng.integers(0, 2000, 12).tolist(), rng.random(12).round(2).tolist()))
    schedule = SpeedSchedule.start(1.0, BASE)
    raw_low, raw_high = 1.0, 0.0
    for at_ms, target in changes:
        schedule = schedule.retarget(target, BASE + at_ms * MS, 0.7, fold_ns=None)
        ends = [ramp.end_ns for ramp in schedule.ramps]
        assert ends == sorted(ends)
        u = (np.arange(BASE, BASE + 4 * NS, MS)[:, None] -
             np.array([r.start_ns for r in schedule.ramps])) / np.array(
                 [r.duration_ns for r in schedule.ramps])
        raw = schedule.factor + (smoothstep(u) * [r.step for r in schedule.ramps]).sum(axis=1)
        raw_low, raw_high = min(raw_low, raw.min()), max(raw_high, raw.max())
    assert -1e-12 < raw_low and raw_high < 1.0 + 1e-12       # a convex combination, not clipped
    assert schedule.at([BASE + 100 * NS]).factor[0] == changes[-1][1]


def test_folding_keeps_tau_and_bounds_the_ramps_kept():
    schedule = SpeedSchedule.start(1.0, BASE)
    unfolded = schedule
    for k in range(200):            # a target every 10 ms, each ramp 1 to 50 ms
        target = 0.9 if k % 2 else 1.0
        schedule = schedule.retarget(target, BASE + 10 * k * MS, 0.5)
        unfolded = unfolded.retarget(target, BASE + 10 * k * MS, 0.5, fold_ns=BASE)
    assert len(schedule.ramps) <= 6 and len(unfolded.ramps) == 199    # k = 0: no change
    stamps = BASE + np.arange(1990 * MS, 2200 * MS, MS, dtype=np.int64)
    assert np.allclose(schedule.tau(stamps), unfolded.tau(stamps), rtol=0, atol=1e-12)


def test_at_0_the_plan_clock_stops_exactly_and_resumes_where_it_stopped():
    schedule = schedule_of([(0, 0.0)], ramp_s=0.5)           # stop ramp 0.5 s
    held = BASE + np.arange(500, 3000, 7, dtype=np.int64) * MS
    tau = schedule.tau(held)
    assert np.all(tau == tau[0])
    assert np.all(schedule.at(held).factor == 0.0) and np.all(schedule.at(held).rate == 0.0)
    assert tau[0] == pytest.approx(0.25)                     # int_0^T (1 - S) = T / 2
    resumed = schedule.retarget(1.0, BASE + 3 * NS, 0.5)
    assert resumed.tau([BASE + 3 * NS])[0] == tau[0]
    assert resumed.tau([BASE + 4 * NS])[0] == pytest.approx(0.25 + 0.25 + 0.5)


def test_unscaled_plan_time_is_the_node_clock_as_before():
    schedule = SpeedSchedule.start(1.0, BASE)
    stamps = BASE + np.array([3, 5_000_000_017, 9 * NS], dtype=np.int64)
    assert not schedule.scaled
    assert np.array_equal(schedule.plan_times(stamps, BASE + 3, 0.0), (stamps - BASE - 3) / NS)
    same = schedule.retarget(1.0, BASE, 0.5)                     # no change, no ramp
    assert (same.ramps, same.scaled, same.version) == ((), False, 1)
    assert SpeedSchedule.start(0.5, BASE).scaled


def test_every_stamp_gets_the_same_floats_whatever_array_it_is_in():
    schedule = schedule_of([(0, 0.3), (100, 1.0), (130, 0.0), (400, 0.6)], ramp_s=0.5)
    stamps = BASE + np.arange(0, 1500 * MS, 1_234_567, dtype=np.int64)
    tau, at = schedule.tau(stamps), schedule.at(stamps)
    for i in range(0, len(stamps), 37):
        one = stamps[i:i + 1]
        assert schedule.tau(one)[0] == tau[i]
        alone = schedule.at(one)
        assert (alone.factor[0], alone.rate[0]) == (at.factor[i], at.rate[i])


def test_shifting_moves_the_schedule_with_the_clock():
    schedule = schedule_of([(100, 0.5)])
    moved = schedule.shifted(-3 * NS)
    stamps = BASE + np.arange(0, NS, MS, dtype=np.int64)
    assert np.array_equal(moved.tau(stamps - 3 * NS), schedule.tau(stamps))


def _rotation_vector_rate(q, dt):
    """Return omega of unit quaternions (n, 4) wxyz on a grid of dt: central differences."""
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]])
    return (r[2:] * r[:-2].inv()).as_rotvec() / (2 * dt)


def test_scaled_twist_and_accel_are_the_derivatives_of_the_scaled_poses():
    trajectory = build_trajectory(WaypointRequest(
        np.array([0.0, 1.0, 2.0]),
        np.array([[1, 0, 0, 0], [np.cos(0.4), np.sin(0.4), 0, 0],
                  [np.cos(0.6), 0, np.sin(0.6), 0]]),
        np.array([[0, 0, 0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])))
    schedule = schedule_of([(200, 0.4), (350, 0.0), (900, 1.0)], ramp_s=0.6)
    dt_ns = 200_000
    stamps = BASE + np.arange(0, 2500 * MS, dt_ns, dtype=np.int64)
    sample = scale_sample(trajectory.sample(schedule.plan_times(stamps, BASE, 0.0)),
                          schedule.at(stamps))
    dt = dt_ns / NS
    inner = slice(1, -1)
    v_fd = (sample.p[2:] - sample.p[:-2]) / (2 * dt)
    a_fd = (sample.v[2:] - sample.v[:-2]) / (2 * dt)
    w_fd = _rotation_vector_rate(sample.q, dt)
    alpha_fd = (sample.omega[2:] - sample.omega[:-2]) / (2 * dt)
    for fd, exact in ((v_fd, sample.v), (a_fd, sample.a), (w_fd, sample.omega),
                      (alpha_fd, sample.alpha)):
        scale = np.abs(exact).max()
        assert scale > 0.1
        # central differences of step dt: O(dt^2) error, O(dt) across a knot (the jerk steps)
        assert np.abs(fd - exact[inner]).max() < 1e-3 * scale
    # the accel has no step anywhere: its largest change from tick to tick is tiny
    assert np.abs(np.diff(sample.a, axis=0)).max() < 1e-2 * np.abs(sample.a).max()


@pytest.mark.parametrize('value', [float('nan'), -0.1, 1.5, float('inf'), 'fast'])
def test_bad_factors_are_refused_with_their_name(value):
    with pytest.raises(PlanningError, match='speed_scaling'):
        check_factor('speed_scaling', value)


def test_good_factors_pass():
    assert [check_factor('f', v) for v in (0, 0.25, 1)] == [0.0, 0.25, 1.0]
