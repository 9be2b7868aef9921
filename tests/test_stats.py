"""Chi-square tails against scipy.stats (the independent reference)."""

from __future__ import annotations

import pytest
from scipy.stats import chi2

from collision_sensing.core.stats import chi2_isf, chi2_sf


@pytest.mark.parametrize("dof", range(1, 13))
@pytest.mark.parametrize("p", [0.9, 0.5, 0.1, 1e-4, 1e-10, 1e-15])
def test_isf_and_sf_equal_scipy(dof, p):
    x = chi2_isf(p, dof)
    assert x == pytest.approx(chi2.isf(p, dof), rel=1e-10)
    assert chi2_sf(x, dof) == pytest.approx(p, rel=1e-8)


def test_edges_and_bad_input():
    assert chi2_sf(0.0, 6) == 1.0
    assert chi2_sf(1e4, 6) == pytest.approx(chi2.sf(1e4, 6), abs=1e-300)
    with pytest.raises(ValueError, match="whole number"):
        chi2_sf(1.0, 2.5)
    with pytest.raises(ValueError, match="strictly between"):
        chi2_isf(0.0, 6)


def test_erf_equals_scipy():
    import numpy as np
    from scipy.special import erf as ref

    from collision_sensing.core.stats import erf

    x = np.linspace(-6.0, 6.0, 2001).reshape(1, -1, 1)
    np.testing.assert_allclose(erf(x), ref(x), rtol=1e-14, atol=1e-16)
    assert erf(x).shape == x.shape
