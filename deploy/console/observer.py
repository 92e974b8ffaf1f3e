"""The loop's side of the console: an observer that publishes every step."""
from __future__ import annotations

import time
from typing import Callable

from deploy.frames import jpeg_of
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


def _frame_wall(frame) -> float:
    stamp = getattr(frame, "stamp", None)
    now = time.time()
    return float(stamp) if stamp is not None and abs(float(stamp) - now) < _WALL_SLACK_S else now


class ConsoleObserver(Observer):
    """Publishes each tick to a ``ConsoleSession``; never waits on a viewer.

    A camera frame is offered to the viewers the moment the loop reads it
    (:meth:`on_frame`), with the newest state known, and completed with its
    own state when the step is done (:meth:`on_tick`): the page shows the
    table without waiting for the tracker, the overlay at most one frame
    behind.

    Parameters
    ----------
    session : ConsoleSession
    info : callable(tick) -> dict, optional
        Extra panel data for the tick: goals, errors, path, heartbeats, recording.
    scene : callable() -> scene, optional
        For ticks without a camera frame (the twin on ground truth): what to
        draw, taken at the step (cheap: the twin's positions, copied).
    render : callable(scene) -> image, optional
        Draws that scene; called on the console's thread, only for the frames
        a viewer is ready to take, so the loop never pays for it. Without
        ``scene``, ``render()`` draws the world as it is and is called in the
        loop's thread at every step.
    """

    def __init__(self, session, info: Callable[[Tick], dict] | None = None, render: Callable | None = None,
                 scene: Callable | None = None):
        self.session, self.info, self.render, self.scene = session, info, render, scene
        self._shown = None

    def on_frame(self, frame) -> None:
        self._shown = frame
        self.session.publish_frame(frame.image, _frame_wall(frame), jpeg_of(frame))

    def on_tick(self, tick: Tick) -> None:
        jpeg = None
        if tick.frame is not None:
            img, jpeg = tick.frame.image, jpeg_of(tick.frame)
        elif self.render is not None and self.scene is not None:
            scene, render = self.scene(), self.render
            img = lambda: render(scene)  # noqa: E731
        elif self.render is not None:  # a render() of the world as it is now: only the loop's thread may call it
            img = self.render()
        else:
            img = None
        shown = tick.frame is not None and tick.frame is self._shown
        self.session.publish(img, capture_wall(tick), tick.t, tick.index, tick.state, tick.command, tick.status,
                             self.info(tick) if self.info else {}, jpeg=jpeg, shown=shown)

    def on_event(self, t: float, kind: str, text: str) -> None:
        self.session.hub.event(f"{kind}: {text}" if text else kind)
