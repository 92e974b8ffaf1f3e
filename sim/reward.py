"""The paper's per-action push reward, for the twin's env: defined once in
:mod:`arena.reward`."""
from arena.reward import push_reward, push_rewards

__all__ = ["push_reward", "push_rewards"]
