import numpy as np
import pytest

from arena.light_profile import PROFILES, REACH, profile


@pytest.mark.parametrize("kind", PROFILES)
def test_profiles_peak_at_one_and_vanish_beyond_reach(kind):
    d = np.linspace(0, 2.0, 401)
    p = profile(kind, d, 0.5)
    assert p[0] == 1.0
    assert np.all(np.diff(p) <= 1e-12)
    assert np.all(p[d > REACH[kind] * 0.5 + 1e-9] < 1 / 200)


def test_profile_values():
    assert profile("gaussian", 0.2, 0.2) == pytest.approx(np.exp(-2.0))
    assert profile("cone", 0.05, 0.2) == pytest.approx(0.75)
    assert profile("flat", [0.199, 0.201], 0.2).tolist() == [1.0, 0.0]
    assert np.all(profile("gaussian", [0.0, 1.0], 0.0) == 0.0)
    with pytest.raises(ValueError, match="flat, gaussian, cone"):
        profile("laser", 0.1, 0.2)
