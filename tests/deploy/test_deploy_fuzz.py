"""Every loader raises only its own error (an ArenaError), whatever the bytes, and
what loads also works: hypothesis drives the same mutations as `kbarena bench fuzz`
(which runs 10,000 cases per loader)."""
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from deploy.bench.fuzz import Judge, to_toml, config_seed

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def judges(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    return {name: Judge(name, d) for name in ("messages", "configs", "policy_files", "calibration_files")}


def _check(judge, seed):
    verdict, why = judge.run(judge.make(seed))
    assert verdict != "crash", why


@settings(max_examples=600, **SETTINGS)
@given(st.integers(0, 2**32))
def test_message_decoder(judges, seed):
    _check(judges["messages"], seed)


@settings(max_examples=100, **SETTINGS)
@given(st.integers(0, 2**32))
def test_config_loader(judges, seed):
    _check(judges["configs"], seed)


@settings(max_examples=200, **SETTINGS)
@given(st.integers(0, 2**32))
def test_calibration_loader(judges, seed):
    _check(judges["calibration_files"], seed)


@settings(max_examples=60, **SETTINGS)
@given(st.integers(0, 2**32))
def test_policy_loader(judges, seed):
    _check(judges["policy_files"], seed)


def test_the_seeds_themselves_load(judges):
    """The unmutated inputs load: the fuzzer starts from valid files."""
    import json
    from deploy.bench.fuzz import calibration_seeds, message_seeds, npz_bytes
    for m in message_seeds():
        assert judges["messages"].run(m)[0] == "loaded"
    assert judges["configs"].run(to_toml(config_seed()).encode())[0] == "loaded"
    for doc in calibration_seeds():
        assert judges["calibration_files"].run(json.dumps(doc).encode()) == ("loaded", "")
    j = judges["policy_files"]
    assert j.run(npz_bytes(j.arrays, j.meta)) == ("loaded", "")
    assert j.run(j.bomb)[0] == "refused"


def test_non_utf8_config_is_a_one_line_error_naming_the_file(tmp_path):
    import subprocess
    import sys
    p = tmp_path / "bad.toml"
    p.write_bytes(b'name = "a\xff"\n')
    r = subprocess.run([sys.executable, "-m", "deploy.light_node", "node", "--config", str(p)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and str(p) in r.stderr and "UTF-8" in r.stderr
    assert "Traceback" not in r.stderr


def test_nan_in_a_bound_or_a_limit_is_refused():
    from arena.config import config_from_dict
    from arena.errors import ConfigError
    from arena.light_config import light_driver_config
    with pytest.raises(ConfigError, match="table.bound"):
        config_from_dict({"table": {"bound": [[0, 0], [1, 0], [float("nan"), 1]]}})
    with pytest.raises(ConfigError, match="light_driver.safety.bound"):
        light_driver_config(config_from_dict({"light_driver": {"safety": {"bound": [[0, 0], [1, 0], [1, float("inf")]]}}}))
    with pytest.raises(ConfigError, match="light_driver.safety.max_speed"):
        light_driver_config(config_from_dict({"light_driver": {"safety": {"max_speed": float("nan")}}}))
