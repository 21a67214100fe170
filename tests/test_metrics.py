import numpy as np
import pytest

from bounded_force.metrics import first_contact_time, l2_norm, linf_norm, settling_time

T = np.linspace(0.0, 5.0, 5001)


@pytest.mark.parametrize("e", [0.3, -2.0, 7.5])
def test_constant_error_has_l2_norm_of_its_magnitude(e):
    assert l2_norm(T, np.full(len(T), e), 0.0, 1.0) == pytest.approx(abs(e), rel=1e-12)
    vec = np.tile([e, 2 * e, -2 * e], (len(T), 1))
    assert l2_norm(T, vec, 1.0, 5.0) == pytest.approx(3 * abs(e), rel=1e-12)


def test_sine_rms():
    e = 2.0 * np.sin(2 * np.pi * 3 * T)
    assert l2_norm(T, e, 0.0, 1.0) == pytest.approx(2.0 / np.sqrt(2), rel=1e-5)


def test_window_edges_select_samples():
    e = np.where(T < 1.0, 10.0, 1.0)  # a step exactly at the window edge
    assert l2_norm(T, e, 1.0, 5.0) == pytest.approx(1.0, rel=1e-12)
    assert l2_norm(T, e, 0.0, 0.999) == pytest.approx(10.0, rel=1e-12)
    with pytest.raises(ValueError):
        l2_norm(T, e, 2.0, 2.0)
    with pytest.raises(ValueError, match="fewer than two"):
        l2_norm(T, e, 6.0, 7.0)


def test_linf_contact_and_settling():
    u = np.column_stack([np.sin(T), -3 * np.cos(T), 0 * T])
    np.testing.assert_allclose(linf_norm(u), [1.0, 3.0, 0.0], atol=1e-6)
    f = np.where(T < 0.4, 0.0, 10.0 * (1 - np.exp(-(T - 0.4) / 0.1)))
    assert first_contact_time(T, f) == pytest.approx(0.401, abs=1e-3)
    assert settling_time(T, f, 10.0, 0.2) == pytest.approx(0.4 + 0.1 * np.log(50), abs=2e-3)
    assert first_contact_time(T, 0 * T) is None


def test_a_signal_that_enters_its_band_at_the_very_end_never_settled():
    t = np.linspace(0.0, 5.0, 5001)
    f = np.where(t < 4.95, 11.0, 10.0)  # in the 2 % band only for the last 0.05 s
    assert settling_time(t, f, 10.0, 0.2) is None
    f = np.where(t < 4.5, 11.0, 10.0)
    assert settling_time(t, f, 10.0, 0.2) == pytest.approx(4.5)
