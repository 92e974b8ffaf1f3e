"""The loop's side of the console: an observer that publishes every step."""
from __future__ import annotations

import time
from typing import Callable

from deploy.loop import Observer, Tick

# A frame stamp further than this from the wall clock is on another clock
# (the twin's, a replay's), so the step's own wall time stands in for it.
_WALL_SLACK_S = 86400.0


def capture_wall(tick: Tick) -> float:
    """Wall-clock time (s) the tick's frame was captured, as near as the loop knows it."""
    stamp = getattr(tick.frame, "stamp", None)
    if stamp is not None and abs(float(stamp) - time.time()) < _WALL_SLACK_S:
        return float(stamp)
    return float(tick.wall.get("start", time.time()))


class ConsoleObserver(Observer):
    """Publishes each tick to a ``ConsoleSession``; never waits on a viewer.

    Parameters
    ----------
    session : ConsoleSession
    info : callable(tick) -> dict, optional
        Extra panel data for the tick: goals, errors, path, heartbeats, recording.
    render : callable() -> image, optional
        An image for ticks without a camera frame (the twin on ground truth).
    """

    def __init__(self, session, info: Callable[[Tick], dict] | None = None, render: Callable | None = None):
        self.session, self.info, self.render = session, info, render

    def on_tick(self, tick: Tick) -> None:
        img = tick.frame.image if tick.frame is not None else (self.render() if self.render else None)
        self.session.publish(img, capture_wall(tick), tick.t, tick.index, tick.state, tick.command, tick.status,
                             self.info(tick) if self.info else {})

    def on_event(self, t: float, kind: str, text: str) -> None:
        self.session.hub.event(f"{kind}: {text}" if text else kind)
