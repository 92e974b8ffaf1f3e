"""The one loop: frame source -> tracker -> controller -> ``SafeLight`` -> backend.

Every closed loop of the project runs here -- the twin demo, the push
evaluation, replay of a recorded run, the live table and the controller node --
so the step code is the same in the twin and on the table. A loop is built
from five pieces, each a small protocol with more than one implementation:

``perception``  ``sense() -> Sensed | None`` and ``ended``: where the
                :class:`arena.messages.ArenaState` comes from.
                :class:`TrackerPerception` runs a tracker (``process(frame) ->
                ArenaState``, e.g. ``vision.Pipeline``) on a
                :class:`vision.sources.FrameSource` (camera, video file, image
                folder, the twin's renderer, a recorded MCAP run), so every frame
                passes the source's corrupt/frozen/dropped checks;
                :class:`TruthPerception` hands on the twin's ground truth.
``controller``  anything with ``decide(state: ArenaState) -> LightCommand``:
                the baseline, the routed policy controller, an assembly plan.
``light``       a :class:`light_driver.SafeLight` around any backend (twin,
                projector, DMX, CAN), or anything with the same ``command``,
                ``tick``, ``status`` and ``shutdown``. Commands always pass the
                safety filter and the dead-man; nothing moves a light directly.
``plant``       what happens between two steps. :class:`TwinPlant` steps the
                twin's physics (ticking the light as it goes); :class:`RealTime`
                lets the table's time pass and ticks the light from a thread at
                the light node's rate; :class:`NoPlant` does nothing (replay).
``observers``   :class:`Observer` subclasses that see every :class:`Tick`
                (``on_tick``), notable events (``on_event``) and the start and
                end of the run: the overlay video, the MCAP recorder, a live
                view, a web console, a trace; ``on_frame`` sees each camera
                frame as it is read, before tracking (the console shows it at
                once). An observer never changes the loop.

Time comes from the injected ``clock`` (seconds): the twin's time in the twin,
the frame's capture time in replay, ``time.monotonic`` on the table. The loop
hands that time to the light explicitly, so the dead-man and the speed limits
run on the same clock as everything else and a run in the twin or in replay is
deterministic.

    loop = Loop(TrackerPerception(source, Pipeline(cfg)), controller, light,
                plant=TwinPlant(twin, light, steps=2), clock=lambda: twin.time,
                observers=[recorder, video])
    # arena.geometry.at_goal: the one definition of "at goal"
    result = loop.run(until=lambda tick: at_goal(tick.truth.part(0).pose, goal, 0.02, 0.14),
                      max_steps=4500)

One step (:meth:`Loop.step`) is: sense (frame -> state), decide (state ->
command), command the light, tell the observers, then -- unless ``until`` says
the run is over -- advance the plant. A step where the perception has nothing
(a live camera's read timed out) still ticks the light, so its dead-man sees
the silence. With ``strict=False`` (the table) an exception from the
controller or an observer is logged and counted, and the loop goes on: the
light, which got no command, goes safe on its own. Whatever ends the run, the
light is shut down (dark) first.

The twin's pieces are built by :func:`deploy.demo.twin_light`,
:func:`deploy.demo.twin_plant` and :func:`deploy.demo.twin_tracker`; a
controller by name (``baseline``, ``policy`` ...) by
:func:`deploy.controllers.make_controller`; the camera of a config, or a video
file or recorded run in its place, by :func:`deploy.camera.open_camera`;
recording by :class:`deploy.recorder.RunRecorder`, an observer whose
:meth:`~deploy.recorder.RunRecorder.wrap` also records the frames. Across
processes the same loop runs in the controller node
(:func:`deploy.nodes.controller_loop`): its perception is the newest state
from zenoh and its light a :class:`deploy.nodes.RemoteLight` (the light node's
``SafeLight`` is the one that counts). ``kbarena run`` builds the table's loop
(:mod:`deploy.lab`).
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Protocol, Sequence

from arena.messages import ArenaState, LightCommand, LightStatus

log = logging.getLogger("kbarena.loop")

__all__ = ["Controller", "Perception", "Sensed", "TrackerPerception", "TruthPerception", "FrameClock", "NoLight",
           "Plant", "TwinPlant",
           "RealTime", "NoPlant", "Observer", "Tick", "LoopResult", "Loop"]


# ------------------------------------------------------------------ protocols
class Controller(Protocol):
    def decide(self, state: ArenaState) -> LightCommand:
        ...


@dataclass(frozen=True, eq=False)
class Sensed:
    """What the perception saw this step: the frame (None without a camera),
    the state the controller acts on, and the ground truth where known;
    ``wall`` holds ``time.time()`` (s) at the perception's own stages (``read``:
    the frame source handed the frame over, decoded; ``tracked``: the tracker
    returned; ``received``: a state arrived from another process), merged
    into the tick's ``wall``."""
    state: ArenaState
    frame: object = None            # vision.sources.Frame
    truth: ArenaState | None = None
    wall: dict = field(default_factory=dict)


class Perception(Protocol):
    ended: bool

    def sense(self) -> Sensed | None:
        """The next state, or None when there is none this time (end of stream
        or a timed-out read; ``ended`` tells which)."""
        ...

    def close(self) -> None:
        ...


class TrackerPerception:
    """A tracker on a frame source.

    Parameters
    ----------
    source : vision.sources.FrameSource
        Frames with capture time and sequence number; the source skips corrupt
        frames and flags frozen ones and gaps.
    tracker : object
        ``process(frame) -> ArenaState`` (``vision.Pipeline``).
    timeout : float or None
        Longest wait for a frame, seconds (live cameras); None waits forever.
    truth : callable, optional
        ``truth(frame) -> ArenaState``: ground truth for the frame where the
        source knows it (the twin); defaults to ``frame.truth``.
    clock : FrameClock, optional
        Set to each frame's capture time as it is read.
    """

    def __init__(self, source, tracker, *, timeout: float | None = None,
                 truth: Callable[[object], ArenaState | None] | None = None, clock: "FrameClock | None" = None):
        self.source = source
        self.tracker = tracker
        self.timeout = timeout
        self._truth = truth
        self.clock = clock
        #: Called with each frame as soon as it is read, before the tracker
        #: sees it (:meth:`Observer.on_frame`, set by :meth:`Loop.start`).
        self.frame_listeners: list[Callable[[object], None]] = []

    @property
    def ended(self) -> bool:
        return bool(self.source.ended)

    def sense(self) -> Sensed | None:
        frame = self.source.read(self.timeout)
        if frame is None:
            return None
        read = time.time()
        if self.clock is not None:
            self.clock.t = frame.stamp
        for listen in self.frame_listeners:
            listen(frame)
        state = self.tracker.process(frame)
        tracked = time.time()
        truth = self._truth(frame) if self._truth is not None else getattr(frame, "truth", None)
        return Sensed(state, frame, truth if isinstance(truth, ArenaState) else None,
                      {"read": read, "tracked": tracked})

    def close(self) -> None:
        self.source.close()


class FrameClock:
    """Time as the frames tell it: the capture time (s) of the last frame a
    :class:`TrackerPerception` read (replay, recorded video)."""

    def __init__(self, t0: float = 0.0):
        self.t = float(t0)

    def __call__(self) -> float:
        return self.t


class TruthPerception:
    """The twin's ground truth as the state (no camera, no tracker)."""

    ended = False

    def __init__(self, twin):
        self.twin = twin
        self._seq = 0

    def sense(self) -> Sensed:
        truth = self.twin.truth(seq=self._seq)
        self._seq += 1
        return Sensed(truth, None, truth)

    def close(self) -> None:
        pass


class NoLight:
    """No light at all: a loop that only watches (``kbarena track``, the
    tracker's scenarios) has perception and observers and nothing to command."""

    def command(self, cmd, now=None):
        return None

    def tick(self, now=None):
        return None

    def status(self, now=None):
        return None

    def estop(self, engaged, source="", now=None):
        pass

    def shutdown(self):
        pass


class Plant(Protocol):
    def start(self) -> None:
        ...

    def advance(self) -> None:
        """Let the world move on until the next step is due."""
        ...

    def stop(self) -> None:
        ...


class TwinPlant:
    """The twin's physics between two steps.

    Parameters
    ----------
    twin : sim.world.Twin
    light : SafeLight
        Ticked before each physics step (``tick_light="step"``, a lamp or
        projector that travels towards its target) or not at all between
        commands (``"command"``, the twin's ``step`` light motion, where each
        command is one capped jump).
    steps : int
        Physics steps per loop step (``sim.action_period / sim.dt``).
    """

    def __init__(self, twin, light, steps: int, tick_light: str = "step"):
        if tick_light not in ("step", "command"):
            raise ValueError(f"tick_light must be 'step' or 'command', got {tick_light!r}")
        self.twin = twin
        self.light = light
        self.steps = max(1, int(steps))
        self.tick_light = tick_light

    def start(self) -> None:
        pass

    def advance(self) -> None:
        if self.tick_light == "command":
            self.twin.step(self.steps)
            return
        for _ in range(self.steps):
            self.light.tick(self.twin.time)
            self.twin.step(1)

    def stop(self) -> None:
        pass


class RealTime:
    """The table: time passes on its own; a thread ticks the light at
    ``tick_hz`` so the speed limit and the dead-man run between frames."""

    def __init__(self, light, tick_hz: float = 200.0, clock: Callable[[], float] = time.monotonic):
        self.light = light
        self.period = 1.0 / float(tick_hz)
        self.clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="light-tick", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period):
            try:
                self.light.tick(self.clock())
            except Exception:  # the dead-man still holds: the next tick tries again
                log.exception("light tick failed")

    def advance(self) -> None:
        pass

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None


class NoPlant:
    """Nothing moves between steps (replay: the next frame is the next step)."""

    def start(self) -> None:
        pass

    def advance(self) -> None:
        pass

    def stop(self) -> None:
        pass


# ------------------------------------------------------------------ observers
@dataclass(frozen=True, eq=False)
class Tick:
    """One step of the loop, as the observers see it.

    ``t`` is the loop clock (s) when the step began; ``wall`` holds
    ``time.time()`` (s) at ``start`` (the step began: before the frame was
    read), the perception's own stages (:class:`Sensed`: ``read`` and
    ``tracked`` for a tracker), ``sensed`` (state ready), ``decided`` (command
    left the controller), ``commanded`` (the light took it) and, once every
    observer has seen the tick, ``observed``; ``verdict`` is the light's
    answer to the command (fresh, repeat, old, rejected ...).
    :meth:`stages_ms` turns these into the latency budget of the step."""
    index: int
    t: float
    state: ArenaState | None
    command: LightCommand | None
    verdict: str | None
    status: LightStatus | None
    frame: object = None
    truth: ArenaState | None = None
    wall: dict = field(default_factory=dict)

    def stages_ms(self) -> dict:
        """Where the step's time went, ms: ``grab`` (capture -> the frame in
        hand, decoding included), ``track``, ``upstream``, ``wake`` and
        ``decode`` (a state from another process: capture -> it arrived ->
        the loop's thread took it -> decoded),
        ``controller``, ``light`` (``SafeLight`` and the backend, or the
        publish to a light node), ``observers`` (recorder, console ...), and
        ``to_command`` / ``to_backend`` from capture. Capture is the frame's
        stamp (else the state's) when it is on the wall clock; a stage whose
        marks are missing is left out."""
        w = dict(self.wall)
        stamp = getattr(self.frame, "stamp", None)
        if stamp is None and self.state is not None:
            stamp = self.state.stamp
        if stamp is not None and "start" in w and abs(float(stamp) - w["start"]) < 3600.0:
            w["capture"] = float(stamp)
        marks = (("grab", "capture", "read"), ("track", "read", "tracked"), ("upstream", "capture", "received"),
                 ("wake", "received", "taken"), ("decode", "taken", "sensed"), ("controller", "sensed", "decided"),
                 ("light", "decided", "commanded"), ("observers", "commanded", "observed"),
                 ("to_command", "capture", "decided"), ("to_backend", "capture", "commanded"))
        return {name: (w[b] - w[a]) * 1000.0 for name, a, b in marks if a in w and b in w}


class Observer:
    """Base class of everything that watches the loop; override what you need.
    Observers run in the loop's thread: keep ``on_tick`` short or hand the work
    to a thread of your own."""

    def on_start(self, loop: "Loop") -> None:
        pass

    def on_frame(self, frame) -> None:
        """A frame the moment it is read, before the tracker sees it (a
        perception with a camera only). Runs inside the frame's latency:
        O(1) work only, e.g. handing a reference to a thread of your own."""

    def on_tick(self, tick: Tick) -> None:
        pass

    def on_event(self, t: float, kind: str, text: str) -> None:
        """Notable events: ``start``, ``end``, ``error``, ``estop``, ``reset`` ..."""

    def on_end(self, result: "LoopResult") -> None:
        pass


@dataclass
class LoopResult:
    steps: int = 0
    reason: str = ""
    errors: int = 0
    last: Tick | None = None
    light: LightStatus | None = None


# ------------------------------------------------------------------ the loop
class Loop:
    """See the module docstring.

    Parameters
    ----------
    perception, controller, light, plant
        The pieces of the loop (protocols above); ``plant`` defaults to
        :class:`NoPlant`. A loop that only tracks has ``controller=None``
        (no command is decided) and ``light=None`` (:class:`NoLight`).
    clock : callable
        The loop's time in seconds (twin time, frame time or monotonic).
    observers : sequence of Observer
    strict : bool
        Re-raise an exception from the controller or an observer (twin runs
        and tests) instead of logging and counting it (the table).
    """

    def __init__(self, perception: Perception, controller: Controller | None, light, *, plant: Plant | None = None,
                 clock: Callable[[], float] = time.monotonic, observers: Sequence[Observer] = (),
                 strict: bool = False):
        self.perception = perception
        self.controller = controller
        self.light = light if light is not None else NoLight()
        self.plant = plant or NoPlant()
        self.clock = clock
        self.observers = list(observers)
        self.strict = strict
        self.errors = 0
        self.index = 0
        self._stop = threading.Event()
        self._started = False

    # -- control ----------------------------------------------------------------
    def stop(self) -> None:
        """Ask a running :meth:`run` to end after the current step (thread-safe)."""
        self._stop.set()

    def estop(self, engaged: bool, source: str = "operator") -> None:
        """Engage (latch safe) or reset the light's e-stop, and tell the observers."""
        t = self.clock()
        self.light.estop(engaged, source, t)
        self.event("estop" if engaged else "reset", f"{source}")

    def event(self, kind: str, text: str = "") -> None:
        t = self.clock()
        for obs in self.observers:
            self._guard(obs.on_event, t, kind, text)

    def _guard(self, fn, *args):
        try:
            return fn(*args)
        except Exception:
            if self.strict:
                raise
            self.errors += 1
            log.exception("%s failed", getattr(fn, "__qualname__", fn))
            return None

    # -- the step ---------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        self._started = True
        self.plant.start()
        if hasattr(self.perception, "frame_listeners"):
            self.perception.frame_listeners = [
                (lambda frame, fn=obs.on_frame: self._guard(fn, frame)) for obs in self.observers
                if type(obs).on_frame is not Observer.on_frame]
        for obs in self.observers:
            self._guard(obs.on_start, self)
        self.event("start", type(self.controller).__name__ if self.controller is not None else "tracking only")

    def step(self) -> Tick | None:
        """Sense, decide, command, observe; returns the tick, or None when the
        perception had nothing (the light is still ticked)."""
        t = self.clock()
        start = time.time()
        sensed = self.perception.sense()
        if sensed is None:
            self.light.tick(self.clock())
            return None
        wall = {"start": start, **sensed.wall, "sensed": time.time()}
        cmd = verdict = None
        try:
            if self.controller is not None:
                cmd = self.controller.decide(sensed.state)
        except Exception:
            if self.strict:
                raise
            self.errors += 1
            log.exception("controller failed on state seq %s", sensed.state.seq)
            self.event("error", "controller failed; the light gets no command")
        wall["decided"] = time.time()
        now = self.clock()
        if cmd is not None:
            verdict = self.light.command(cmd, now)
        wall["commanded"] = time.time()
        tick = Tick(self.index, t, sensed.state, cmd, verdict, self.light.status(now), sensed.frame,
                    sensed.truth, wall)
        self.index += 1
        for obs in self.observers:
            self._guard(obs.on_tick, tick)
        wall["observed"] = time.time()
        return tick

    def run(self, *, until: Callable[[Tick], bool] | None = None, max_steps: int | None = None,
            time_limit: float | None = None) -> LoopResult:
        """Step until ``until(tick)`` is true, the perception ends, ``max_steps``
        steps, the clock passes ``time_limit`` (s) or :meth:`stop`; then the
        light goes dark, the plant stops and the observers hear the end."""
        result = LoopResult()
        self.start()
        try:
            while True:
                if self._stop.is_set():
                    result.reason = "stopped"
                    break
                if max_steps is not None and result.steps >= max_steps:
                    result.reason = "max_steps"
                    break
                if time_limit is not None and self.clock() >= time_limit:
                    result.reason = "time_limit"
                    break
                tick = self.step()
                if tick is None:
                    if self.perception.ended:
                        result.reason = "end_of_stream"
                        break
                    continue
                result.steps += 1
                result.last = tick
                if until is not None and until(tick):
                    result.reason = "until"
                    break
                self.plant.advance()
        except BaseException as e:
            result.reason = f"error: {type(e).__name__}"
            raise
        finally:
            self.close(result)
        return result

    def close(self, result: LoopResult | None = None) -> LoopResult:
        """Dark first, then stop the plant, tell the observers, close the perception."""
        result = result or LoopResult(steps=self.index, reason="closed")
        try:
            self.light.shutdown()
        finally:
            self.plant.stop()
            result.errors = self.errors
            try:
                result.light = self.light.status()
            except Exception:
                result.light = None
            self.event("end", result.reason)
            for obs in self.observers:
                self._guard(obs.on_end, result)
            self.perception.close()
        return result
