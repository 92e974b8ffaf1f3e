"""Pre-flight checks before the loop runs on the table (``kbarena check``;
``kbarena run`` runs them first).

Each check gives one line -- ``ok``, or ``FAIL`` with what is wrong:

- every calibration file the config names exists, loads, is no older than
  ``lab.max_calibration_age_days``, and the camera calibration has the
  configured camera resolution;
- the camera (or its stand-in) delivers a frame of the configured resolution;
- the light bound lies on the table;
- the dead-man watchdog is armed (a finite timeout, and the light is safe
  while no command comes);
- the light answers (the light node over zenoh, or the backend in-process);
- an e-stop round trip works: engaged, the light reports ``estop``; reset, it
  leaves it.
"""
from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass
from pathlib import Path

from arena.errors import ArenaError


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str

    def line(self) -> str:
        return f"{'ok  ' if self.ok else 'FAIL'} {self.name}: {self.detail}"


CAL_KINDS = {("camera", "calibration"): "camera", ("projector", "map"): "projector", ("dmx", "lamp"): "lamp",
             ("can", "lamp"): "lamp"}


def _named_calibrations(cfg):
    """(kind, path as written) of every calibration file the run will load."""
    if cfg.camera.calibration:
        yield "camera", Path(cfg.camera.calibration)
    ld = cfg.raw.get("light_driver", {}) if isinstance(cfg.raw, dict) else {}
    backend = ld.get("backend")
    for (sec, key), kind in CAL_KINDS.items():
        if sec == "camera":
            continue
        sub = ld.get(sec) if isinstance(ld.get(sec), dict) else {}
        if sub.get(key) and backend == sec:
            yield kind, Path(sub[key])


def check_calibrations(cfg, max_age_days: float) -> list[Check]:
    from arena import calibfile

    out = []
    base = Path(cfg.file).parent if cfg.file else Path(".")
    for kind, rel in _named_calibrations(cfg):
        path = rel if rel.is_absolute() else base / rel
        name = f"calibration {kind}"
        if not path.is_file():
            out.append(Check(name, False, f"{path}: no such file"))
            continue
        try:
            doc = calibfile.load_document(path, kind)
            model = calibfile.load(path, kind)
        except ArenaError as e:
            out.append(Check(name, False, str(e)))
            continue
        age = None
        try:
            created = _dt.datetime.fromisoformat(str(doc.get("created")))
            if created.tzinfo is None:
                created = created.replace(tzinfo=_dt.timezone.utc)
            age = (_dt.datetime.now(_dt.timezone.utc) - created).total_seconds() / 86400.0
        except ValueError:
            pass
        if age is None:
            out.append(Check(name, False, f"{path}: no readable 'created' date"))
            continue
        if age > max_age_days:
            out.append(Check(name, False, f"{path}: {age:.0f} days old, lab.max_calibration_age_days = "
                                          f"{max_age_days:g}; calibrate again"))
            continue
        if kind == "camera" and (model.width, model.height) != (cfg.camera.width, cfg.camera.height):
            out.append(Check(name, False, f"{path}: {model.width}x{model.height}, the camera is "
                                          f"{cfg.camera.width}x{cfg.camera.height}"))
            continue
        out.append(Check(name, True, f"{path} ({age:.1f} days old)"))
    if not out:
        out.append(Check("calibration", True, "no calibration files named (nominal camera model)"))
    return out


def check_camera(cfg, camera: str | None, timeout: float = 5.0) -> Check:
    from .camera import open_camera

    try:
        src = open_camera(cfg, camera)
    except ArenaError as e:
        return Check("camera", False, str(e))
    try:
        frame = src.read(timeout)
    finally:
        src.close()
    if frame is None:
        return Check("camera", False, f"{src.name}: no frame within {timeout:g} s")
    h, w = frame.shape
    if (w, h) != (cfg.camera.width, cfg.camera.height):
        return Check("camera", False, f"{src.name}: frames are {w}x{h}, camera.width x height is "
                                      f"{cfg.camera.width}x{cfg.camera.height}")
    return Check("camera", True, f"{src.name}: {w}x{h}")


def check_bound(cfg, ld) -> Check:
    w, h = cfg.table.width / 2, cfg.table.height / 2
    off = [(x, y) for x, y in ld.safety.bound if abs(x) > w + 1e-9 or abs(y) > h + 1e-9]
    if off:
        return Check("light bound", False, f"corner {off[0]} lies off the {cfg.table.width} x {cfg.table.height} m "
                                           "table (light_driver.safety.bound)")
    return Check("light bound", True, f"{len(ld.safety.bound)} corners on the table")


def check_watchdog(ld) -> Check:
    t = ld.watchdog.timeout_ms
    if not (0 < t <= 2000):
        return Check("watchdog", False, f"light_driver.watchdog.timeout_ms = {t:g}: must be within (0, 2000]")
    return Check("watchdog", True, f"dead-man after {t:g} ms without a fresh command, safe mode "
                                   f"{ld.watchdog.safe_mode}")


def check_light_local(light) -> list[Check]:
    """The backend in this process: it opened; safe without commands; e-stop round trip."""
    out = [Check("light", True, f"backend {light.driver.name}, link {light.driver.link}")]
    light.tick()
    st = light.status()
    out.append(Check("dead-man", st.state != "armed", f"light {st.state} with no command"))
    light.estop(True, "preflight")
    engaged = light.status().state
    light.estop(False, "preflight")
    released = light.status().state
    ok = engaged == "estop" and released != "estop"
    out.append(Check("e-stop", ok, f"engaged -> {engaged}, reset -> {released}"))
    return out


def check_light_node(session, topics, timeout: float = 3.0) -> list[Check]:
    """The light node over zenoh: it answers, is safe without commands, and an
    e-stop round trip comes back in its status."""
    from arena.codec import decode, encode
    from arena.messages import EStop, LightStatus

    got: list[LightStatus] = []
    sub = session.declare_subscriber(topics.light_status, lambda s: got.append(decode(s.payload.to_bytes(),
                                                                                      LightStatus)))

    def wait(pred):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if got and pred(got[-1]):
                return got[-1]
            time.sleep(0.02)
        return None

    try:
        first = wait(lambda s: True)
        if first is None:
            return [Check("light node", False, f"no LightStatus on {topics.light_status} within {timeout:g} s")]
        out = [Check("light node", True, f"backend {first.backend}, link {first.link}, {first.state}")]
        out.append(Check("dead-man", first.state != "armed" or (first.command_age or 0) < 1.0,
                         f"light {first.state}" + (f", last command {first.command_age:.2f} s ago"
                                                   if first.command_age is not None else "")))
        session.put(topics.estop, encode(EStop(time.time(), int(time.time() * 1000), True, "preflight")))
        engaged = wait(lambda s: s.state == "estop")
        session.put(topics.estop, encode(EStop(time.time(), int(time.time() * 1000) + 1, False, "preflight")))
        released = wait(lambda s: s.state != "estop")
        ok = engaged is not None and released is not None
        out.append(Check("e-stop", ok, f"engaged -> {engaged.state if engaged else 'no answer'}, reset -> "
                                       f"{released.state if released else 'still estop'}"))
        return out
    finally:
        sub.undeclare()


def preflight(cfg, *, camera: str | None = None, light=None, session=None, topics=None,
              check_the_camera: bool = True) -> list[Check]:
    """Every check; ``light`` a SafeLight in this process, or ``session`` and
    ``topics`` to ask the light node."""
    from arena.light_config import light_driver_config

    from .lab_config import lab_config

    lab = lab_config(cfg)
    checks = check_calibrations(cfg, lab.max_calibration_age_days)
    if check_the_camera:
        checks.append(check_camera(cfg, camera))
    try:
        ld = light_driver_config(cfg)
    except ArenaError as e:
        return checks + [Check("light_driver", False, str(e))]
    checks += [check_bound(cfg, ld), check_watchdog(ld)]
    if light is not None:
        checks += check_light_local(light)
    elif session is not None:
        checks += check_light_node(session, topics)
    return checks
