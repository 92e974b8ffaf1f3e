"""``firmware`` robots: the twin runs the Kilobot program in ``firmware/``,
built for the host, for every robot (as Kilombo does).

Each robot's body is the ``phototaxis`` model's: one off-centre light sensor
with its angular response, a pivot about a leg at the robot's own left and
right rates (motor variation), drawn from the generator in the same order, so
a firmware swarm and a Python swarm of the same seed start alike. What differs
is who decides: here the C program's ``loop()`` reads ``get_ambientlight()``
and sets the motors, on every robot's own kilolib clock (``kilo_ticks``,
``TICKS_PER_SEC``, a random phase per robot), and the motors' output moves the
body: left motor alone pivots left, right alone pivots right, both drive
straight at ``max_speed``, none stops. All robots run in one C call per
physics step (their states in per-robot arrays the host kilolib swaps in).

The robots start as if the overhead controller had just sent RUN. ``ohc()``
delivers an overhead-controller message (RUN, WAKEUP = pause, RESET, SLEEP,
VOLTAGE, BOOT and the bootloader's pages); it is thread-safe and takes
effect at the next step. Robots show kilolib's battery colours while in its
VOLTAGE state (``led``).
"""
from __future__ import annotations

import ctypes
import threading
from collections import deque
from functools import lru_cache

import numpy as np

from arena.config import RobotsConfig

from .firmware_build import host_library
from .firmware_params import firmware_params
from .kilobots import ADC_LEVELS, PhototaxisModel

# kilolib message types (kilolib's message.h)
BOOT, BOOTPGM_PAGE, BOOTPGM_SIZE, RESET, SLEEP, WAKEUP, CHARGE, VOLTAGE, RUN = range(0x80, 0x89)
# kilolib run states (sim/firmware_host/kilobot_host.h)
SLEEPING, IDLE, BATTERY, RUNNING, CHARGING, BOOTLOADER = range(6)
MODE_NAMES = ("sleeping", "idle", "battery", "running", "charging", "bootloader")
# The calibrated duty cycles the twin's robots carry (KiloGUI's usual values);
# a robot's pivot and straight rates at them are the body's rates.
CALIBRATION = (70, 70, 70, 70)
# Battery readings (10-bit) the twin's robots carry: a charged swarm with
# some robots lower.
BATTERY_RANGE = (600, 720)

_P = ctypes.c_void_p


class _Swarm(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int32)] + [(k, _P) for k in (
        "state", "ticks", "tick_no", "phase", "uid", "calib", "mode", "fresh", "duty", "motors_on", "out",
        "color", "light", "voltage", "spinups", "loops", "turn")]


# name, dtype, width (per robot)
_ARRAYS = (("ticks", np.uint32, 1), ("tick_no", np.int64, 1), ("phase", np.float64, 1), ("uid", np.uint16, 1),
           ("calib", np.uint8, 4), ("mode", np.uint8, 1), ("fresh", np.uint8, 1), ("duty", np.uint8, 2),
           ("motors_on", np.uint8, 1), ("out", np.uint8, 2), ("color", np.uint8, 1), ("light", np.int16, 1),
           ("voltage", np.int16, 1), ("spinups", np.uint32, 1), ("loops", np.uint32, 1), ("turn", np.float64, 1))


@lru_cache(maxsize=None)
def _library(program: str = "phototaxis") -> ctypes.CDLL:
    lib = ctypes.CDLL(str(host_library(program)))
    lib.kb_state_size.restype = ctypes.c_size_t
    lib.kb_state_size.argtypes = []
    for name, args in (("kb_boot", [ctypes.c_void_p, ctypes.c_int32, ctypes.c_int32]),
                       ("kb_restart", [ctypes.c_void_p]),
                       ("kb_message", [ctypes.c_void_p, ctypes.c_uint8]),
                       ("kb_due", [ctypes.c_void_p, ctypes.c_double, ctypes.c_double]),
                       ("kb_step", [ctypes.c_void_p, ctypes.c_double, ctypes.c_double])):
        f = getattr(lib, name)
        f.restype = ctypes.c_int32 if name in ("kb_due", "kb_step") else None
        f.argtypes = args
    return lib


def battery_band(color: int) -> str:
    """What kilolib's battery colour (RGB() bits) says about the 10-bit
    battery reading."""
    return {0b001100: "> 682", 0b110000: "649-682", 0b001111: "615-648", 0b000011: "<= 614"}.get(int(color), "?")


class FirmwareModel(PhototaxisModel):
    name = "firmware"

    def __init__(self, cfg: RobotsConfig, n: int, rng: np.random.Generator):
        self.params = firmware_params()
        super().__init__(self.params.robot_config(cfg), n, rng)
        self._lib = _library()
        self._tick = self.params.tick_s
        self._arr: dict[str, np.ndarray] = {}
        self.state = np.zeros((n, self._lib.kb_state_size()), dtype=np.uint8)
        for name, dt, w in _ARRAYS:
            self._arr[name] = np.zeros((n, w) if w > 1 else n, dtype=dt)
        self._sw = _Swarm(n, self.state.ctypes.data, *(self._arr[k].ctypes.data for k, _, _ in _ARRAYS))
        self._ref = ctypes.byref(self._sw)
        a = self._arr
        a["calib"][:] = CALIBRATION
        a["voltage"][:] = np.random.default_rng(n).integers(BATTERY_RANGE[0], BATTERY_RANGE[1] + 1, n)
        # The first pivot and the sensing phase are the ones the Python model
        # drew: kilo_uid's parity picks the first pivot, and the clock phase
        # and count put the first sensing tick at the drawn sensing time.
        a["uid"][:] = 2 * np.arange(n) + (self.turn < 0)
        k = self.params.sense_ticks
        m = np.minimum(np.floor(self.next_sense / self._tick), k - 1)
        a["phase"][:] = self.next_sense - m * self._tick
        self._lib.kb_boot(self._ref, 0, n)
        a["ticks"][:] = (-(m + 1)) % k
        self._lib.kb_restart(self._ref)
        self._inbox: deque = deque()
        self._lock = threading.Lock()
        self._pages: dict[int, bytes] = {}
        self._page_total: int | None = None
        self.flashed: bytes | None = None

    # ------------------------------------------------------------ the robots
    @property
    def mode(self) -> np.ndarray:
        """kilolib's run state per robot (SLEEPING ... BOOTLOADER)."""
        return self._arr["mode"]

    @property
    def led(self) -> np.ndarray:
        """Each robot's LED as kilolib's RGB() bits."""
        return self._arr["color"]

    def led_rgb(self) -> np.ndarray:
        """(n, 3) LED colour, floats in [0, 1]."""
        c = self._arr["color"].astype(np.int32)
        return np.stack([c & 3, (c >> 2) & 3, (c >> 4) & 3], -1) / 3.0

    @property
    def motors(self) -> np.ndarray:
        """(n, 2) what each robot's left and right motors get (duty cycle)."""
        return self._arr["out"]

    @property
    def battery(self) -> np.ndarray:
        """Each robot's 10-bit battery reading (get_voltage())."""
        return self._arr["voltage"]

    def counters(self) -> dict:
        """loop() calls and spinup kicks, summed over the swarm."""
        return {"loops": int(self._arr["loops"].sum()), "spinups": int(self._arr["spinups"].sum())}

    # ------------------------------------------------------------ the OHC
    def ohc(self, msg_type: int, payload: bytes = b"") -> None:
        """A message the overhead controller broadcasts; applied at the next step.

        Parameters
        ----------
        msg_type : int
            kilolib message type: RUN, WAKEUP (pause), RESET, SLEEP, VOLTAGE,
            CHARGE, BOOT, BOOTPGM_SIZE (payload[0] = pages), BOOTPGM_PAGE
            (payload = page number + 128 bytes).
        payload : bytes
            The message's data bytes.
        """
        with self._lock:
            self._inbox.append((int(msg_type), bytes(payload)))

    def _deliver(self) -> None:
        with self._lock:
            msgs = list(self._inbox)
            self._inbox.clear()
        for t, payload in msgs:
            if t == BOOTPGM_SIZE:
                self._page_total = payload[0] if payload else None
                self._pages = {}
            elif t == BOOTPGM_PAGE:
                if len(payload) >= 1:
                    self._pages[payload[0]] = payload[1:]
            else:
                self._lib.kb_message(self._ref, t)
            if (t in (BOOTPGM_SIZE, BOOTPGM_PAGE) and self._page_total
                    and all(p in self._pages for p in range(self._page_total))):
                self._boot_program()

    def _boot_program(self) -> None:
        """The bootloader has every page: the new program starts (kilolib
        IDLE, waiting for RUN). The twin keeps running the host build of
        firmware/; ``flashed`` holds the image the robots received."""
        self.flashed = b"".join(self._pages[p] for p in range(self._page_total))
        self._pages, self._page_total = {}, None
        boot = np.flatnonzero(self._arr["mode"] == BOOTLOADER)
        for i in boot:
            self._lib.kb_boot(self._ref, int(i), int(i) + 1)

    # ------------------------------------------------------------ stepping
    def command(self, t: float, xy: np.ndarray, light, dt: float) -> np.ndarray:
        if self._inbox:
            self._deliver()
        a = self._arr
        if self._lib.kb_due(self._ref, t, self._tick):
            r = self.sense(xy, light)
            a["light"][:] = np.rint(r * ADC_LEVELS)
        still = self._lib.kb_step(self._ref, t, self._tick)
        self.turn = a["turn"]
        mean, half = self._pivot_table(dt)
        p = half * self.turn[:, None]
        p += mean
        if still:
            out = a["out"]
            left, right = out[:, 0] > 0, out[:, 1] > 0
            p[left == right] = (0.0, 1.0)
            p[left & right, 0] = self.cfg.max_speed
        v = self.u * p[:, 0]
        self.u = self.u * p[:, 1]
        return v.view(float).reshape(-1, 2)

    # ------------------------------------------------------------ state
    def get_state(self) -> dict:
        st = super().get_state()
        st["fw_state"] = self.state.copy()
        for k, arr in self._arr.items():
            st["fw_" + k] = arr.copy()
        return st

    def set_state(self, st: dict) -> None:
        st = dict(st)
        np.copyto(self.state, st.pop("fw_state"))
        for k in list(st):
            if k.startswith("fw_"):
                np.copyto(self._arr[k[3:]], st.pop(k))
        super().set_state(st)

    def set_heading(self, heading: np.ndarray) -> None:
        """Robots put down facing ``heading``: their programs restart (as
        after a reset and RUN) with their clocks where they are."""
        super().set_heading(heading)
        self._lib.kb_restart(self._ref)


def firmware_period_s() -> float:
    """Seconds between two readings of the firmware."""
    p = firmware_params()
    return p.sense_ticks / p.ticks_per_sec


__all__ = ["FirmwareModel", "battery_band", "firmware_period_s", "MODE_NAMES"]
