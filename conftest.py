"""Suite-wide test settings.

At the repository root, not in tests/: a conftest in tests/ would put tests/ on
sys.path, where tests/vision, tests/light_driver ... shadow the real packages.
"""
from hypothesis import settings

# Hypothesis' per-example deadline is a wall-clock limit: on a busy machine it
# fails tests whose logic is fine. Property tests here check results, not time.
settings.register_profile("kbarena", deadline=None)
settings.load_profile("kbarena")
