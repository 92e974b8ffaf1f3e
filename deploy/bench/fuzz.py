"""Loader fuzzing: every loader raises only its own error, whatever the bytes.

For each loader (messages, configs, policy files, calibration files) seeded
cases are made from a valid input: bytes flipped, inserted, cut or spliced
with garbage and non-UTF-8, values swapped for NaN, infinities, zero, huge
integers, empty or deeply nested containers, shapes and types changed, and
(for policies) zip bombs. A case counts as a crash when the loader raises
anything but an ``ArenaError``, or loads something that then fails in use
(a message that does not round-trip, a config whose light cannot be
clamped, a policy whose decision is not finite, a calibration that does not
aim or project).
"""
from __future__ import annotations

import copy
import io
import json
import math
import random
import sys
import tempfile
import time
import traceback
import zipfile
from pathlib import Path

import numpy as np

from arena.errors import ArenaError

REPO = Path(__file__).resolve().parents[2]
LOADERS = ("messages", "configs", "policy_files", "calibration_files")

NASTY = [float("nan"), float("inf"), -float("inf"), 0, 0.0, -1, -1e300, 1e308, 10**400, 2**63, -2**63, "", "x" * 5000,
         [], {}, None, True, False, [[[[[[[[1]]]]]]]], [1] * 1000, {"a": {"b": {"c": 1}}}, "nan", 1e-320]


def add_arguments(p):
    p.add_argument("--cases", type=int, default=10000, help="cases per loader")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--loaders", default=",".join(LOADERS), help="which loaders")


# -- mutations ------------------------------------------------------------------------


def mutate_bytes(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(6)
        i = rng.randrange(len(b) + 1) if b else 0
        if op == 0 and b:
            b[min(i, len(b) - 1)] = rng.randrange(256)
        elif op == 1:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
        elif op == 2 and b:
            del b[i:i + rng.randint(1, 64)]
        elif op == 3:
            b = b[:i]
        elif op == 4:
            b[i:i] = rng.choice([b"\xff\xfe", b"\xc3\x28", b"\x00", b"[" * 3000, b"{" * 100, b"9" * 500, b"\xed\xa0\x80"])
        else:
            j = rng.randrange(len(b) + 1) if b else 0
            b[i:i] = b[j:j + rng.randint(1, 200)]
    return bytes(b)


def _paths(d, prefix=()):
    if isinstance(d, dict):
        yield prefix
        for k, v in d.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(d, list):
        yield prefix
        for i, v in enumerate(d[:20]):
            yield from _paths(v, prefix + (i,))
    else:
        yield prefix


def _pick(nasty, rng):
    return copy.deepcopy(rng.choice(nasty))  # never share (and later mutate) one of the NASTY containers


def mutate_tree(d, rng: random.Random, nasty=NASTY):
    """A copy of a JSON-like tree with one to three places replaced, removed or added."""
    d = json.loads(json.dumps(d))
    for _ in range(rng.randint(1, 3)):
        paths = [p for p in _paths(d) if p]
        if not paths:
            return _pick(nasty, rng)
        p = rng.choice(paths)
        parent = d
        for k in p[:-1]:
            parent = parent[k]
        k = p[-1]
        op = rng.randrange(4)
        if op == 0 and isinstance(parent, dict):
            del parent[k]
        elif op == 1 and isinstance(parent, dict):
            parent[rng.choice(["extra", "nan", str(k) + "x"])] = _pick(nasty, rng)
        elif op == 2 and isinstance(parent[k], float):
            parent[k] = rng.choice([parent[k] * rng.choice([-1, 0, 1e6, 1e-6]), parent[k] + 1, float("nan")])
        else:
            parent[k] = _pick(nasty, rng)
    return d


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    return '""'  # None has no TOML form


def to_toml(d: dict) -> str:
    """A small TOML writer for the fuzzer's mutated configs (inline tables below the top level)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                lines.append(f"[[{json.dumps(str(k))}]]")
                lines += [f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in x.items()]
        else:
            lines.insert(0, f"{json.dumps(str(k))} = {_toml_value(v)}")
    for k, v in tables:
        lines.append(f"[{json.dumps(str(k))}]")
        lines += [f"{json.dumps(str(a))} = {_toml_value(b)}" for a, b in v.items()]
    return "\n".join(lines) + "\n"


# -- seeds -----------------------------------------------------------------------------


def message_seeds() -> list[bytes]:
    from arena.codec import encode
    from arena.messages import ArenaState, EStop, Heartbeat, LightCommand, LightOutput, LightStatus, PartState, LightObs
    st = ArenaState(1.5, 3, [1, 2], [[0.1, 0.2], [-0.1, 0.0]], [0.3, np.nan],
                    (PartState(0, "square", 0.1, 0.0, 0.2, False, 1.5),), LightObs(0.0, 0.1, 0.2, 0.8))
    return [encode(m) for m in (st, LightCommand(1.0, 5, 0.1, 0.2, 0.5, 0.2, "controller", False),
                                LightStatus(1.0, 2, "armed", 0.1, None, False, 0.01, "up", "dmx", "ok"),
                                Heartbeat(1.0, 1, "light"), EStop(1.0, 2, False, "alice"),
                                LightOutput(1.0, 3, 0.1, 0.1, 1.0, 0.1))]


def config_seed() -> dict:
    import tomllib
    d = tomllib.loads((REPO / "deploy" / "configs" / "demo.toml").read_text())
    d.setdefault("table", {})["bound"] = [[-0.5, -0.4], [0.5, -0.4], [0.5, 0.4], [-0.5, 0.4]]
    d["light_driver"] = {"backend": "dmx", "safety": {"max_speed": 0.5, "max_intensity": 0.9},
                         "watchdog": {"timeout_ms": 300}, "commands": {"max_age_ms": 500, "sources": ["controller"]},
                         "dmx": {"port": "/dev/ttyUSB0", "fixture": {"address": 1, "pan": 1, "dimmer": 6}}}
    d["zenoh"] = {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"]}
    return d


def calibration_seeds() -> list[dict]:
    from arena.models import CameraModel, LampModel, ProjectorMap
    cam = CameraModel.overhead(1.2, 0.9, 640, 480)
    docs = []
    for kind, model in (("camera", cam), ("table", cam.homography(0.0)),
                        ("projector", ProjectorMap.fit_rectangle(1.2, 0.9, 1280, 800)),
                        ("lamp", LampModel(np.array([0.1, -0.2, 2.0]), pan_scale=1.0, tilt_scale=1.0))):
        docs.append({"kind": kind, "version": 1, "created": "2026-01-01T00:00:00+00:00", "residuals": {"rms": 0.1},
                     "model": model.to_dict()})
    return docs


def policy_seed_arrays() -> tuple[dict, dict]:
    """A small policy cut from a shipped one (the first 10 support states; the
    top-left block of a Cholesky factor is the factor of the top-left block)."""
    z = np.load(REPO / "deploy" / "policies" / "square_w0.npz", allow_pickle=False)
    meta = json.loads(str(z["metadata"]))
    arrays = {k: z[k] for k in z.files if k != "metadata"}
    S = 10
    for k in ("support_light", "support_points", "support_counts", "alpha"):
        arrays[k] = arrays[k][:S]
    arrays["chol_zz"] = arrays["chol_zz"][:S, :S]
    for k in [k for k in arrays if k.startswith("value_")]:
        arrays[k] = arrays[k][:S]
    meta["n_support"] = S
    return arrays, meta


def npz_bytes(arrays: dict, meta: dict, compressed: bool = True) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, metadata=np.array(json.dumps(meta)), **arrays)
    return buf.getvalue()


def zip_bomb(size: int = 2 * 1024**3) -> bytes:
    """A tiny zip whose one .npy entry claims to unpack to ``size`` bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("alpha.npy", "w", force_zip64=True) as fh:
            chunk = bytes(1024 * 1024)
            for _ in range(size // len(chunk) // 64):  # stays small on disk; claims plenty
                fh.write(chunk)
    return buf.getvalue()


# -- the loaders and how each case is judged -------------------------------------------


class Judge:
    """Runs one case; ``verdict`` is ``loaded``, ``refused`` or ``crash``."""

    def __init__(self, loader: str, tmp: Path):
        self.loader = loader
        self.tmp = tmp
        if loader == "policy_files":
            self.arrays, self.meta = policy_seed_arrays()
            self.bomb = zip_bomb(256 * 1024**2)

    def make(self, seed: int) -> bytes:
        rng = random.Random(seed)
        if self.loader == "messages":
            base = rng.choice(message_seeds_cached())
            if rng.random() < 0.5:
                return mutate_bytes(base, rng)
            return json.dumps(mutate_tree(json.loads(base), rng), allow_nan=True).encode()
        if self.loader == "configs":
            base = config_seed_cached()
            if rng.random() < 0.35:
                return mutate_bytes(to_toml(base).encode(), rng)
            return to_toml(mutate_tree(base, rng)).encode()
        if self.loader == "calibration_files":
            base = rng.choice(calibration_seeds_cached())
            if rng.random() < 0.3:
                return mutate_bytes(json.dumps(base).encode(), rng)
            doc = json.loads(json.dumps(base))
            doc["model"] = mutate_tree(doc["model"], rng, NASTY + [0.0, 1e-9, -1.0, 1e6])
            if rng.random() < 0.2:
                doc = mutate_tree(doc, rng)
            return json.dumps(doc, allow_nan=True).encode()
        # policy files
        r = rng.random()
        if r < 0.02:
            return self.bomb
        if r < 0.4:
            return mutate_bytes(npz_bytes(self.arrays, self.meta, rng.random() < 0.5), rng)
        arrays = dict(self.arrays)
        meta = self.meta
        if r < 0.6:
            meta = mutate_tree(meta, rng)
        else:
            k = rng.choice(sorted(arrays))
            a = np.array(arrays[k], dtype=float if arrays[k].dtype.kind == "f" else arrays[k].dtype)
            op = rng.randrange(6)
            if op == 0 and a.size:
                a = a.astype(float)
                a.flat[rng.randrange(a.size)] = rng.choice([np.nan, np.inf, 1e308, -1e308, 0.0])
            elif op == 1:
                a = a.reshape(-1)[: max(0, a.size - rng.randint(1, 5))]
            elif op == 2:
                a = np.zeros_like(a)
            elif op == 3:
                a = a.astype(rng.choice([np.float32, np.int8, np.complex128, np.bool_]))
            elif op == 4:
                a = np.array(["text"] * max(1, min(a.size, 4)))
            else:
                a = a * rng.choice([1e12, -1.0, 1e-12])
            arrays[k] = a
        return npz_bytes(arrays, meta, rng.random() < 0.5)

    def run(self, data: bytes) -> tuple[str, str]:
        try:
            use = self._load(data)
        except ArenaError:
            return "refused", ""
        except Exception as e:  # the point of the fuzzer: anything else is a crash
            return "crash", f"{type(e).__name__}: {str(e)[:120]} | {traceback.format_exc(limit=-2)[-300:]}"
        try:
            problem = use()
        except Exception as e:
            return "crash", f"loaded, then failed in use: {type(e).__name__}: {str(e)[:120]}"
        return ("crash", f"loaded, then failed in use: {problem}") if problem else ("loaded", "")

    def _file(self, data: bytes, name: str) -> Path:
        p = self.tmp / name
        p.write_bytes(data)
        return p

    def _load(self, data: bytes):
        if self.loader == "messages":
            from arena.codec import decode, encode
            msg = decode(data)

            def use():
                back = decode(encode(msg))
                return None if type(back) is type(msg) else "does not round-trip"
            return use
        if self.loader == "configs":
            from arena.config import load_config
            from arena.light_config import light_driver_config
            cfg = light_driver_config(load_config(self._file(data, "arena.toml")))

            def use():
                from light_driver.safety import SafetyFilter
                f = SafetyFilter(cfg.safety)
                f.set_target(5.0, -5.0, 1.0, 0.1)
                out = f.step(0.0)
                b = np.asarray(cfg.safety.bound)
                ok = np.all(np.isfinite([out.x, out.y])) and b[:, 0].min() - 1e-9 <= out.x <= b[:, 0].max() + 1e-9
                return None if ok else f"clamped target {out.x}, {out.y} outside the bound"
            return use
        if self.loader == "calibration_files":
            from arena import calibfile
            p = self._file(data, "calib.json")
            doc = calibfile.load_document(p)
            model = calibfile.load(p)

            def use():
                with np.errstate(all="ignore"):
                    k = doc["kind"]
                    if k == "lamp":
                        pan, tilt = model.aim(np.array([[0.1, 0.05]]))
                        v = np.asarray(model.spot(float(np.ravel(pan)[0]), float(np.ravel(tilt)[0])), float)
                        if np.any(np.isfinite(v)) and not np.allclose(v.reshape(-1), (0.1, 0.05), atol=1e-3):
                            in_reach = np.all(np.isfinite(np.ravel(pan))) and np.all(np.isfinite(np.ravel(tilt)))
                            return None if not in_reach else "aims somewhere else than asked"
                    elif k == "camera":
                        v = model.project(model.center[None] + model.R.T @ np.array([0.0, 0.0, 1.0]))
                    elif k == "table":
                        v = model.to_table(model.to_pixels(np.array([[0.0, 0.0]])))
                    else:
                        v = model.to_projector(np.array([[0.0, 0.0]]))
                        model.pixels_per_metre()
                    return None if np.all(np.isfinite(v)) else "non-finite result"
            return use
        from controller.policy import load_policy
        pol = load_policy(self._file(data, "policy.npz"))

        def use():
            a = pol.act(np.array([-0.1, 0.02]), np.array([[-0.2, 0.0], [-0.22, 0.03], [-0.18, -0.02]]))
            return None if np.all(np.isfinite(a)) else "non-finite action"
        return use


_CACHE: dict = {}


def message_seeds_cached():
    return _CACHE.setdefault("m", message_seeds())


def config_seed_cached():
    return _CACHE.setdefault("c", config_seed())


def calibration_seeds_cached():
    return _CACHE.setdefault("k", calibration_seeds())


def run(args) -> dict:
    out = {}
    with tempfile.TemporaryDirectory(prefix="kbarena-fuzz-") as d:
        for loader in [x.strip() for x in args.loaders.split(",") if x.strip()]:
            if loader not in LOADERS:
                from arena.errors import ConfigError
                raise ConfigError(None, "--loaders", f"unknown loader {loader!r}; known: {', '.join(LOADERS)}")
            judge = Judge(loader, Path(d))
            counts = {"loaded": 0, "refused": 0, "crash": 0}
            examples = []
            t0 = time.monotonic()
            for i in range(args.cases):
                v, why = judge.run(judge.make(args.seed + i))
                counts[v] += 1
                if v == "crash" and len(examples) < 5:
                    examples.append(why)
                if (i + 1) % 1000 == 0:
                    print(f"bench fuzz: {loader} {i + 1}/{args.cases}: {counts}", file=sys.stderr, flush=True)
            out[loader] = {"cases": args.cases, "crashes": counts["crash"], "refused": counts["refused"],
                           "loaded": counts["loaded"], "seconds": round(time.monotonic() - t0, 1)}
            if examples:
                out[loader]["first_crashes"] = examples
    return out
