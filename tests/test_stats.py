import numpy as np
from hypothesis import given, settings, strategies as st
from scipy import stats as ss

from headcheck.stats import Moments

arrays = st.lists(st.floats(min_value=-1e3, max_value=1e3, allow_nan=False), min_size=0, max_size=60)


def _ref(x):
    x = np.asarray(x, float)
    m = x.mean()
    d = x - m
    return len(x), m, (d**2).sum(), (d**3).sum(), (d**4).sum()


@given(arrays, arrays, arrays)
@settings(max_examples=200)
def test_merge_equals_one_pass(a, b, c):
    x = a + b + c
    m = Moments.from_array(a).merge(Moments.from_array(b)).merge(Moments.from_array(c))
    if not x:
        assert m.n == 0
        return
    n, mean, m2, m3, m4 = _ref(x)
    scale = max(1.0, float(np.max(np.abs(x))))
    assert m.n == n
    assert abs(m.mean - mean) <= 1e-9 * scale
    assert abs(m.m2 - m2) <= 1e-8 * scale**2 * n
    assert abs(m.m3 - m3) <= 1e-7 * scale**3 * n
    assert abs(m.m4 - m4) <= 1e-7 * scale**4 * n


@given(arrays, arrays)
def test_merge_is_commutative(a, b):
    ab = Moments.from_array(a) + Moments.from_array(b)
    ba = Moments.from_array(b) + Moments.from_array(a)
    assert ab.n == ba.n
    np.testing.assert_allclose([ab.mean, ab.m2, ab.m3, ab.m4], [ba.mean, ba.m2, ba.m3, ba.m4],
                               rtol=1e-9, atol=1e-6)


def test_chunked_million_matches_numpy_to_1e12():
    rng = np.random.default_rng(5)
    x = 37.0 + rng.standard_normal(4_000_000) * 0.01  # large offset: a naive sum-of-powers fails here
    m = Moments.from_chunks(np.array_split(x, 97))
    assert m.n == x.size
    assert abs(m.mean / x.mean() - 1) < 1e-12
    assert abs(m.var / x.var(ddof=1) - 1) < 1e-12
    assert abs(m.excess_kurtosis - ss.kurtosis(x)) < 1e-9
    assert abs(m.skewness - ss.skew(x)) < 1e-9


def test_kurtosis_of_laws():
    # exact: normal 0, uniform -1.2; MC tolerance 5 SE with SE ~ sqrt(24/n) for the normal
    rng = np.random.default_rng(1)
    n = 400_000
    assert abs(Moments.from_array(rng.standard_normal(n)).excess_kurtosis) < 5 * np.sqrt(24 / n)
    assert abs(Moments.from_array(rng.uniform(-1, 1, n)).excess_kurtosis + 1.2) < 0.02
