"""The paper's per-action reward for a translation/rotation ratio ``w``:
defined once in :mod:`arena.reward` (``paper_reward`` is its name here)."""
from arena.reward import push_reward as paper_reward

__all__ = ["paper_reward"]
