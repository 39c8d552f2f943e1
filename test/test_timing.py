"""Timing laws s(t) of the point-to-point planner (paper eq. 14)."""

from hypothesis import assume, given, settings, strategies as st
import numpy as np
from orientation_planner.errors import PlanningError
from orientation_planner.core.timing import check_law, LAWS, POLYNOMIAL_LAWS, timing_law
import pytest

T = 2.5
EXACT = 1e-12


def test_laws_listed():
    assert set(LAWS) == {'cubic', 'quintic', 'septic', 'harmonic', 'cycloidal'}


@pytest.mark.parametrize('law', LAWS)
def test_eq14_boundary_conditions(law):
    (s0, ds0, _, _), (s1, ds1, _, _) = timing_law(np.array([0.0, T]), T, law).T
    assert s0 == pytest.approx(0.0, abs=EXACT)
    assert ds0 == pytest.approx(0.0, abs=EXACT)
    assert s1 == pytest.approx(1.0, abs=EXACT)
    assert ds1 == pytest.approx(0.0, abs=EXACT)


@pytest.mark.parametrize('law', LAWS)
def test_monotone_and_symmetric(law):
    t = np.linspace(0.0, T, 2001)
    s, ds, dds, _ = timing_law(t, T, law)
    assert np.all(np.diff(s) >= 0)
    assert np.all(ds >= -EXACT)
    assert np.all((s >= 0) & (s <= 1 + EXACT))
    # Every law of LAWS is symmetric: s(T - t) = 1 - s(t); its speed peaks at T / 2.
    np.testing.assert_allclose(s[::-1], 1.0 - s, atol=EXACT)
    np.testing.assert_allclose(ds[::-1], ds, atol=EXACT)
    assert t[np.argmax(ds)] == pytest.approx(T / 2, abs=T / 2000)


@pytest.mark.parametrize('law', LAWS)
def test_derivatives_match_finite_differences(law):
    t = np.linspace(0.05, T - 0.05, 97)
    h = 1e-5
    values = timing_law(t, T, law)
    plus, minus = timing_law(t + h, T, law), timing_law(t - h, T, law)
    fd = (plus - minus) / (2 * h)
    for order in range(3):
        scale = max(1.0, np.abs(values[order + 1]).max())
        np.testing.assert_allclose(fd[order], values[order + 1], atol=1e-6 * scale)


def test_cubic_is_the_papers_polynomial():
    t = np.linspace(0.0, T, 11)
    s, ds, dds, ddds = timing_law(t, T, 'cubic')
    np.testing.assert_allclose(s, 3 * t ** 2 / T ** 2 - 2 * t ** 3 / T ** 3, atol=EXACT)
    np.testing.assert_allclose(ds, 6 * t / T ** 2 - 6 * t ** 2 / T ** 3, atol=EXACT)
    np.testing.assert_allclose(dds, 6 / T ** 2 - 12 * t / T ** 3, atol=EXACT)
    np.testing.assert_allclose(ddds, -12 / T ** 3, atol=EXACT)


@pytest.mark.parametrize('law, zero_orders', [('quintic', (2,)), ('septic', (2, 3)),
                                              ('cycloidal', (2,))])
def test_higher_order_end_conditions(law, zero_orders):
    ends = timing_law(np.array([0.0, T]), T, law)
    for order in zero_orders:
        np.testing.assert_allclose(ends[order], 0.0, atol=1e-9)


def test_harmonic_formula():
    t = np.linspace(0.0, T, 9)
    s, ds, _, _ = timing_law(t, T, 'harmonic')
    np.testing.assert_allclose(s, (1 - np.cos(np.pi * t / T)) / 2, atol=EXACT)
    np.testing.assert_allclose(ds, np.pi / (2 * T) * np.sin(np.pi * t / T), atol=EXACT)


@pytest.mark.parametrize('law', LAWS)
def test_clamped_outside(law):
    t = np.array([-10.0, -1e-9, T + 1e-9, T + 10.0])
    s, ds, dds, ddds = timing_law(t, T, law)
    np.testing.assert_allclose(s, [0.0, 0.0, 1.0, 1.0], atol=EXACT)
    for derivative in (ds, dds, ddds):
        np.testing.assert_array_equal(derivative, 0.0)


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(LAWS), st.floats(0.01, 100.0), st.floats(-0.5, 1.5))
def test_duration_scaling(law, duration, tau):
    # s_T(t) = s_1(t / T); the k-th derivative scales by T^-k. Compared on the unit law's scale
    # (rounding of tau T / T moves its values by about 1e-13 there, 1e-3 of the tolerance),
    # and not within 1e-9 of the ends, where a law's higher derivatives jump and rounding
    # picks the side (tau = -5e-324, T = 0.5: t = -0.0 is inside the law, tau outside).
    assume(min(abs(tau), abs(tau - 1.0)) > 1e-9)
    scaled = timing_law(tau * duration, duration, law)
    unit = timing_law(tau, 1.0, law)
    np.testing.assert_allclose(scaled * duration ** np.arange(4), unit, rtol=1e-9, atol=1e-9)


def test_shapes():
    assert timing_law(0.3, T).shape == (4,)
    assert timing_law(np.linspace(0, 1, 7), T).shape == (4, 7)


@pytest.mark.parametrize('law', ['linear', 'Cubic', '', None])
def test_unknown_law(law):
    with pytest.raises(PlanningError, match='timing_law'):
        timing_law(0.5, T, law)
    with pytest.raises(PlanningError, match='unknown law'):
        check_law(law)


@pytest.mark.parametrize('duration', [0.0, -1.0, np.nan, np.inf])
def test_bad_duration(duration):
    with pytest.raises(PlanningError, match='duration'):
        timing_law(0.5, duration, 'cubic')


@pytest.mark.parametrize('law', sorted(POLYNOMIAL_LAWS))
def test_polynomial_laws_are_numpys_polynomials_bit_for_bit(law):
    """Horner's rule on the kept coefficients gives numpy Polynomial's values and derivatives."""
    coefficients = {'cubic': [0, 0, 3, -2], 'quintic': [0, 0, 0, 10, -15, 6],
                    'septic': [0, 0, 0, 0, 35, -84, 70, -20]}[law]
    poly = np.polynomial.Polynomial(coefficients)
    rng = np.random.default_rng(5)
    for tau in (rng.random(1000), np.array(0.3), rng.random((5, 7)),
                np.array([0.0, 1.0, -0.0, np.nan])):
        expected = np.stack([poly.deriv(order)(tau) for order in range(4)])
        got = timing_law(tau, 1.0, law)            # on T = 1 s: s(t) = s(tau), exactly
        assert got.shape == expected.shape and got.tobytes() == expected.tobytes()
