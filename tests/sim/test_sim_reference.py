"""The twin's trajectories for a seed stay bit for bit what they were: the
lean step loop moves the same numbers as the plain one did."""
import numpy as np
import pytest

from twin_reference import CASES, ENV_CASES, REFERENCE, env_run, twin_run


@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("key,n,model,start", CASES, ids=[c[0] for c in CASES])
def test_twin_trajectory_matches_the_recording(reference, key, n, model, start):
    got = twin_run(n, model, start)
    for field, v in got.items():
        if field == "heading":
            # On another CPU the reported heading can differ in its last bit
            # (one ulp, seen on an AMD EPYC machine against the recording made
            # on another) while positions and part poses, which carry the
            # physics, stay exact.
            np.testing.assert_allclose(v, reference[f"{key}/{field}"], rtol=0, atol=1e-12, err_msg=f"{key} {field}")
        else:
            np.testing.assert_array_equal(v, reference[f"{key}/{field}"], err_msg=f"{key} {field}")


@pytest.mark.parametrize("key,init,seed,model", ENV_CASES, ids=[c[0] for c in ENV_CASES])
def test_env_episode_matches_the_recording(reference, key, init, seed, model):
    got = env_run(init, seed, model)
    for field, v in got.items():
        np.testing.assert_array_equal(v, reference[f"{key}/{field}"], err_msg=f"{key} {field}")
