"""fddflight.fdd.iir.lfilter: scipy's bits for first-order filters, scipy's own path else."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from fddflight.fdd import iir
from fddflight.fdd.evaluation import Narendra
from fddflight.fdd.iir import lfilter


def _same_bits(got: np.ndarray, expect: np.ndarray) -> bool:
    """Shape, dtype and every byte (signed zeros and NaN payloads too); a longdouble's
    padding bytes are not its value, so it is compared by value."""
    if got.shape != expect.shape or got.dtype != expect.dtype:
        return False
    if got.dtype == np.longdouble and np.dtype(np.longdouble).itemsize > 8:
        return bool(np.array_equal(got, expect, equal_nan=True))
    return np.ascontiguousarray(got).tobytes() == np.ascontiguousarray(expect).tobytes()


def _cases(n: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    for k in range(n):
        rows, cols = int(rng.integers(0, 11)), int(rng.integers(0, 400))
        x = rng.standard_normal((rows, cols)) * 10 ** rng.uniform(-6, 6)
        if k % 3 == 0:
            x = np.abs(x)  # |r|, as the Narendra filter sees it
        if k % 7 == 0:
            x = x[:, ::2]  # a strided view
        b = rng.standard_normal(int(rng.integers(1, 3)))
        if k % 5 == 0:
            b[0] = 0.0
        a = np.array([rng.uniform(0.2, 3.0) if k % 2 else 1.0, rng.uniform(-0.999, 0.999)])
        if k % 11 == 0 and x.size:  # one-coefficient denominator: scipy's FIR path
            a, b = a[:1], np.r_[b, 0.25][:2]
        yield k, x, b, a, rng


def test_first_order_bits_equal_scipy():
    for k, x, b, a, _rng in _cases(400):
        expect = signal.lfilter(b, a, x, axis=-1)
        got = lfilter(b, a, x, axis=-1)
        assert _same_bits(got, expect), (k, b, a, x.shape)


def test_first_order_with_state_bits_equal_scipy():
    for k, x, b, a, rng in _cases(200, seed=8):
        zi = rng.standard_normal((x.shape[0], 1))
        y0, z0 = signal.lfilter(b, a, x, axis=-1, zi=zi)
        y1, z1 = lfilter(b, a, x, axis=-1, zi=zi)
        assert _same_bits(y1, y0) and _same_bits(z1, z0), (k, b, a)


def test_one_dimensional_and_continued_pass_equal_one_pass():
    # a pass continued from its own final state is the one pass, bit for bit (the
    # tuning's prefix/tail split relies on it)
    x = np.abs(np.random.default_rng(3).standard_normal(1000))
    b, a = Narendra(0.7, 1.3, 0.2, 1 / 120).theta_coefficients()
    whole = lfilter(b, a, x)
    assert _same_bits(whole, signal.lfilter(b, a, x))
    head, zf = lfilter(b, a, x[:371], zi=np.zeros(1))
    tail, _ = lfilter(b, a, x[371:], zi=zf)
    assert np.array_equal(np.r_[head, tail], whole)


def test_narendra_integral_of_a_constant():
    # alpha = 0, beta = 1: theta_n = g sum_{k<n} e^(n-1-k) c = g c (1 - e^n) / (1 - e),
    # the discrete closed form, to 1e-12 relative
    nar = Narendra(0.0, 1.0, 0.5, 0.01)
    b, a = nar.theta_coefficients()
    c, n = 2.0, np.arange(2000)
    g, e = float(b[1]), -float(a[1])
    expect = c * g * (1.0 - e**n) / (1.0 - e)
    np.testing.assert_allclose(lfilter(b, a, np.full(n.size, c)), expect, rtol=1e-12, atol=0)


def test_nan_and_inf_propagate_as_in_scipy():
    x = np.array([[1.0, np.nan, 2.0, 3.0], [np.inf, 1.0, 0.0, -1.0], [-0.0, 0.0, -0.0, 1.0]])
    for b in ([0.0, 0.5], [0.3, 0.5], [-0.0, 0.5]):
        assert _same_bits(lfilter(b, [1.0, -0.5], x), signal.lfilter(b, [1.0, -0.5], x))


@pytest.mark.parametrize(
    "b, a, x, kw",
    [
        ([0.1, 0.2, 0.3], [1.0, -0.5, 0.1], np.ones((2, 9)), {}),  # second order
        ([0.5], [1.0], np.ones((2, 9)), {}),  # FIR of one tap
        ([0.5, 0.5], [1.0], np.array([[1.0, np.inf, 1.0, 1.0]]), {}),  # FIR: inf stays inf
        ([0.5, 0.5], np.array([1.0, -0.5], dtype=np.longdouble), np.ones((2, 9)), {}),
        ([0.5, 0.5], [1.0, -0.5j], np.ones((2, 9)), {}),  # complex coefficients
        ([0.0, 0.5], [1.0, -0.5], np.ones((9, 2)), {"axis": 0}),  # another axis
        ([0.0, 0.5], [1.0, -0.5], np.ones((2, 3, 9)), {}),  # three dimensions
        ([0.0, 0.5], [1.0, -0.5], np.ones((2, 9), dtype=np.float32), {}),  # float32
    ],
)
def test_other_filters_go_to_scipy(b, a, x, kw):
    assert _same_bits(lfilter(b, a, x, **kw), signal.lfilter(b, a, x, **kw))


@pytest.mark.parametrize(
    "x_shape, zi",
    [
        ((9,), np.zeros(())),
        ((9,), np.zeros((1, 1))),
        ((3, 9), np.zeros(3)),
        ((3, 9), np.zeros((1, 3))),
        ((1, 9), np.zeros((1, 1))),  # scipy's own shape: compiled
        ((3, 9), np.zeros((3, 1), dtype=complex)),
    ],
)
def test_states_of_other_shapes_or_types_behave_as_in_scipy(x_shape, zi):
    x = np.abs(np.random.default_rng(2).standard_normal(x_shape))
    b, a = [0.1, 0.5], [1.0, -0.5]
    try:
        expect = signal.lfilter(b, a, x, zi=zi)
    except ValueError:
        with pytest.raises(ValueError):
            lfilter(b, a, x, zi=zi)
        return
    got = lfilter(b, a, x, zi=zi)
    assert _same_bits(got[0], expect[0]) and _same_bits(got[1], expect[1])


def test_empty_numerator_is_scipys_error():
    with pytest.raises(ValueError):
        lfilter([], [1.0, -0.5], np.ones((2, 9)))


def test_the_kernel_refuses_arrays_of_other_sizes():
    kernel = iir.compiled_filter()
    with pytest.raises(ValueError, match="needs y of that shape"):
        kernel(np.ones((6, 5)), 0.1, 0.2, 0.3, np.zeros(1), np.empty((1, 5)), np.empty(1))


def test_bad_state_shape_is_scipys_error():
    with pytest.raises(ValueError):
        lfilter([0.0, 0.5], [1.0, -0.5], np.ones((3, 9)), zi=np.zeros((2, 1)))


def test_the_compiled_filter_is_built_from_the_source_beside_it():
    # else every test above compares scipy with itself
    assert iir.compiled_filter() is not None, "fddflight.fdd._iir is not built"


def test_without_the_build_scipy_filters(monkeypatch):
    monkeypatch.setattr(iir, "compiled_filter", lambda: None)
    x = np.abs(np.random.default_rng(5).standard_normal((6, 50)))
    y, zf = lfilter([0.0, 0.5], [1.0, -0.5], x, zi=np.ones((6, 1)))
    y0, z0 = signal.lfilter([0.0, 0.5], [1.0, -0.5], x, zi=np.ones((6, 1)))
    assert np.array_equal(y, y0) and np.array_equal(zf, z0)
