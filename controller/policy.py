"""Learned object-movement policies (weighted sparse GP over swarm states) and their files.

A policy file is one ``.npz`` of plain numeric arrays plus a ``metadata`` entry
holding JSON text (w, part shape, robots trained with, bandwidths, kernel, GP
parameters, training config, format version).  It is read with
``allow_pickle=False``; every problem found on load names the file and the key.

Actions are light displacements in metres in the policy's frame (part-centred,
world axes, push direction +x).  The GP works in units of ``action_scale`` so
its prior variance is meaningful whatever the step size; returned actions are
clipped to a norm of ``max_action``.
"""
from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from arena.atomic import atomic_open
from arena.errors import ArenaError
from controller.embedding import SupportEmbedding, SwarmBatch, mmd2_gram_fast
from controller.kernels import Bandwidths, KernelSpec, StateBatch, other_distances
from controller.prior import PushPrior, prior_from_dict
from controller.sparse_gp import SparseGP
from controller.value import ValueFunction

__all__ = ["PolicyFileError", "GPPolicy", "clip_norm", "save_policy", "load_policy", "read_metadata",
           "FORMAT", "VERSION"]

FORMAT = "kbarena-policy"
VERSION = 1


class PolicyFileError(ArenaError, ValueError):
    def __init__(self, file, message: str, key: str | None = None):
        self.file = str(file)
        self.key = key
        super().__init__(f"{file}" + (f", key '{key}'" if key else "") + f": {message}")


def clip_norm(a: np.ndarray, max_norm: float) -> np.ndarray:
    """Row vectors ``a`` (..., 2) with their norm capped at ``max_norm``."""
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return a * np.minimum(1.0, max_norm / np.maximum(n, 1e-300))


@dataclass
class GPPolicy:
    """Gaussian policy: mean from a weighted sparse GP, state-dependent std.

    With no support states it is the GP prior: the prior mean (zero motion, or
    the hand-made push field of :class:`controller.prior.PushPrior`), the
    largest std.  The GP models the residual of the actions about that mean.
    """

    support: StateBatch | None
    gp: SparseGP
    bandwidths: Bandwidths | None
    kernel: KernelSpec = field(default_factory=KernelSpec)
    action_scale: float = 0.015
    max_action: float = 0.015
    metadata: dict = field(default_factory=dict)
    # The critic and state value of the last training update (for value plots).
    value: ValueFunction | None = None
    prior_mean: PushPrior | None = None

    def __post_init__(self) -> None:
        self._embedding = None

    @staticmethod
    def prior(prior_variance: float = 0.1, noise_variance: float = 0.05, *, action_scale: float = 0.015,
              max_action: float = 0.015, metadata: dict | None = None,
              prior_mean: PushPrior | None = None) -> "GPPolicy":
        gp = SparseGP(np.zeros((0, 2)), np.zeros((0, 0)), prior_variance, noise_variance)
        return GPPolicy(None, gp, None, KernelSpec(), action_scale, max_action, dict(metadata or {}),
                        prior_mean=prior_mean)

    def prior_actions(self, states: StateBatch) -> np.ndarray:
        """The prior mean action (B, 2) in metres (zeros without a prior mean)."""
        if self.prior_mean is None:
            return np.zeros((len(states), 2))
        return self.prior_mean(states)

    @property
    def n_support(self) -> int:
        return 0 if self.support is None else len(self.support)

    @property
    def w(self) -> float | None:
        return self.metadata.get("w")

    # -- kernel rows against the support states -------------------------------
    def _support_embedding(self) -> SupportEmbedding:
        if self._embedding is None:
            self._embedding = SupportEmbedding(self.support.swarm, self.bandwidths.robots,
                                               spacing=self.kernel.grid_spacing)
        return self._embedding

    def kernel_rows(self, states: StateBatch) -> np.ndarray:
        """Unit-peak state kernel k(states, support), (B, S)."""
        emb = self._support_embedding()
        if len(states) == 1:
            d_swarm = emb.mmd2(states.swarm.points[0, : states.swarm.counts[0]])[None, :]
        else:
            d_swarm = mmd2_gram_fast(states.swarm, self.support.swarm, self.bandwidths.robots,
                                     method=self.kernel.mmd_method, spacing=self.kernel.grid_spacing,
                                     self_b=emb.self_support)
        d_light = other_distances(states.light, self.support.light, self.bandwidths.light)
        return np.exp(-0.5 * (self.kernel.other_weight * d_light + self.kernel.swarm_weight * d_swarm))

    # -- decisions --------------------------------------------------------------
    def mean_and_std(self, states: StateBatch) -> tuple[np.ndarray, np.ndarray]:
        """Mean action (B, 2) in metres and std (B,) in metres."""
        if self.n_support == 0:
            mean = np.zeros((len(states), 2))
            std = self.gp.std(np.zeros((len(states), 0)))
        else:
            k = self.kernel_rows(states)
            mean, std = self.gp.mean(k), self.gp.std(k)
        return mean * self.action_scale + self.prior_actions(states), std * self.action_scale

    def act_batch(self, states: StateBatch, rngs=None, *, clip: bool = True) -> np.ndarray:
        """Actions (B, 2), metres; ``rngs`` one Generator per state to sample, None for the mean.

        ``clip=False`` returns the sample before its norm is capped at
        ``max_action``: training stores that, so that the GP is fit to the
        distribution it sampled from (the capped samples are shorter on average
        than the mean wherever the mean is near the cap, and a GP fit to them
        would shrink its steps iteration by iteration)."""
        mean, std = self.mean_and_std(states)
        if rngs is not None:
            noise = np.stack([r.standard_normal(2) for r in rngs]) if len(states) else np.zeros((0, 2))
            mean = mean + std[:, None] * noise
        return clip_norm(mean, self.max_action) if clip else mean

    def act(self, light, robots, rng: np.random.Generator | None = None) -> np.ndarray:
        """One decision from a part-centred state: light (2,), robots (N, 2)."""
        robots = np.asarray(robots, dtype=np.float64).reshape(-1, 2)
        if len(robots) == 0:
            raise ValueError("a policy decision needs at least one robot")
        states = StateBatch(np.asarray(light, dtype=np.float64).reshape(1, 2), SwarmBatch.single(robots))
        return self.act_batch(states, None if rng is None else [rng])[0]

    def sample_actions(self, states: StateBatch, n: int, rng: np.random.Generator, *,
                       clip: bool = True) -> np.ndarray:
        """``n`` actions per state (n, B, 2), metres, sharing one kernel evaluation;
        ``clip=False`` leaves their norm uncapped (as training stores them)."""
        mean, std = self.mean_and_std(states)
        noise = rng.standard_normal((n, len(states), 2))
        a = mean[None] + std[None, :, None] * noise
        return clip_norm(a, self.max_action) if clip else a

    # -- arrays for files and worker processes --------------------------------
    def to_arrays(self, *, include_value: bool = True) -> tuple[dict, dict]:
        meta = dict(self.metadata)
        meta.update({
            "format": FORMAT, "version": VERSION,
            "prior_variance": self.gp.prior_variance, "noise_variance": self.gp.noise_variance,
            "action_scale": self.action_scale, "max_action": self.max_action,
            "kernel": {"swarm_weight": self.kernel.swarm_weight, "other_weight": self.kernel.other_weight,
                       "mmd_method": self.kernel.mmd_method, "grid_spacing": self.kernel.grid_spacing},
            "bandwidths": None if self.bandwidths is None else self.bandwidths.to_dict(),
            "n_support": self.n_support,
            "prior_mean": None if self.prior_mean is None else self.prior_mean.to_dict(),
        })
        arrays = {}
        if self.n_support:
            arrays = {"support_light": self.support.light, "support_points": self.support.swarm.points,
                      "support_counts": self.support.swarm.counts, "alpha": self.gp.alpha,
                      "chol_zz": self.gp.chol_zz}
        if include_value and self.value is not None:
            arrays.update(self.value.to_arrays())
        meta["has_value"] = bool(include_value and self.value is not None)
        return arrays, meta

    @staticmethod
    def from_arrays(arrays: dict, meta: dict, *, source="policy") -> "GPPolicy":
        return _build(arrays, meta, source)


# ---------------------------------------------------------------- files
_REQUIRED_META = {"format": str, "version": int, "w": (int, float), "part": str, "n_robots": int,
                  "prior_variance": (int, float), "noise_variance": (int, float),
                  "action_scale": (int, float), "max_action": (int, float), "kernel": dict,
                  "bandwidths": (dict, type(None)), "n_support": int}


def save_policy(path, policy: GPPolicy) -> Path:
    """Write ``policy`` to ``path`` (.npz); metadata must hold w, part and n_robots."""
    arrays, meta = policy.to_arrays()
    for key in ("w", "part", "n_robots"):
        if key not in meta:
            raise ValueError(f"policy metadata needs {key!r} before it can be saved")
    path = Path(path)
    text = json.dumps(meta, sort_keys=True, default=_json_default)
    # A reader (or a killed training run) never sees half a policy file.
    with atomic_open(path) as fh:
        np.savez_compressed(fh, metadata=np.array(text), **arrays)
    return path


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer, np.floating)):
        return o.item()
    raise TypeError(f"cannot store {type(o).__name__} in policy metadata")


# -- limits a policy file must keep before it is read (a zip bomb, a huge file) --
MAX_FILE_BYTES = 256 * 1024 * 1024
MAX_MEMBERS = 64
MAX_UNPACKED_BYTES = 1024 * 1024 * 1024
MAX_RATIO = 200.0


def _check_zip(path: Path) -> None:
    """Refuse what ``np.load`` must not unpack: too big, too many members, or
    members that inflate far beyond their packed size."""
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise PolicyFileError(path, f"{size} bytes is larger than a policy file can be ({MAX_FILE_BYTES})")
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError, NotImplementedError) as e:
        raise PolicyFileError(path, f"not a policy file (npz archive): {e}") from None
    if len(infos) > MAX_MEMBERS:
        raise PolicyFileError(path, f"{len(infos)} entries; a policy file has at most {MAX_MEMBERS}")
    total = 0
    for i in infos:
        total += i.file_size
        if i.file_size > 1024 * 1024 and i.file_size > MAX_RATIO * max(i.compress_size, 1):
            raise PolicyFileError(path, f"entry inflates {i.file_size / max(i.compress_size, 1):.0f}-fold "
                                        "(a zip bomb?)", key=i.filename[:60])
    if total > MAX_UNPACKED_BYTES:
        raise PolicyFileError(path, f"unpacks to {total} bytes, more than {MAX_UNPACKED_BYTES}")


def _decision_test(policy: "GPPolicy", path) -> None:
    """One decision on a plausible state: a file that loads must also decide."""
    n = max(1, min(int(policy.metadata.get("n_robots", 15) or 15), 200))
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    robots = np.stack([-0.15 + 0.04 * np.cos(ang), 0.04 * np.sin(ang)], 1)
    try:
        with np.errstate(all="ignore"):
            a = policy.act(np.array([-0.1, 0.0]), robots)
            mean, std = policy.mean_and_std(StateBatch(np.array([[-0.1, 0.0]]), SwarmBatch.single(robots)))
    except Exception as e:  # whatever the arrays do to the maths, the file is what is wrong
        raise PolicyFileError(path, f"fails its first decision ({type(e).__name__}: {str(e)[:80]})") from None
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(mean)) and np.all(np.isfinite(std)) and np.all(std >= 0)):
        raise PolicyFileError(path, "its first decision is not a finite action")


def _open(path):
    path = Path(path)
    if not path.is_file():
        raise PolicyFileError(path, "no such policy file")
    _check_zip(path)
    try:
        npz = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, zlib.error) as e:
        raise PolicyFileError(path, f"not a policy file (npz archive): {e}") from None
    if not isinstance(npz, np.lib.npyio.NpzFile):
        raise PolicyFileError(path, "not a policy file: a bare .npy array, expected an .npz archive")
    return path, npz


def _read_meta(path, npz) -> dict:
    if "metadata" not in npz.files:
        raise PolicyFileError(path, "missing", key="metadata")
    try:
        raw = npz["metadata"]
    except ValueError as e:
        raise PolicyFileError(path, f"unreadable: {e}", key="metadata") from None
    if raw.dtype.kind != "U" or raw.shape != ():
        raise PolicyFileError(path, "must be a JSON text", key="metadata")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as e:
        raise PolicyFileError(path, f"bad JSON: {e}", key="metadata") from None
    if not isinstance(meta, dict):
        raise PolicyFileError(path, "must be a JSON object", key="metadata")
    for key, typ in _REQUIRED_META.items():
        if key not in meta:
            raise PolicyFileError(path, "missing", key=f"metadata.{key}")
        if not isinstance(meta[key], typ) or isinstance(meta[key], bool):
            raise PolicyFileError(path, f"has the wrong type {type(meta[key]).__name__}", key=f"metadata.{key}")
    if meta["format"] != FORMAT:
        raise PolicyFileError(path, f"must be {FORMAT!r}, got {meta['format']!r}", key="metadata.format")
    if meta["version"] != VERSION:
        raise PolicyFileError(path, f"unsupported version {meta['version']}; this code reads {VERSION}",
                              key="metadata.version")
    if not 0.0 <= meta["w"] <= 1.0:
        raise PolicyFileError(path, f"must lie in [0, 1], got {meta['w']}", key="metadata.w")
    for key in ("prior_variance", "noise_variance", "action_scale", "max_action"):
        if not meta[key] > 0:
            raise PolicyFileError(path, f"must be positive, got {meta[key]}", key=f"metadata.{key}")
    return meta


def read_metadata(path) -> dict:
    path, npz = _open(path)
    with npz:
        return _read_meta(path, npz)


def load_policy(path) -> GPPolicy:
    """Read and validate a policy file; raises PolicyFileError naming the problem."""
    path, npz = _open(path)
    try:
        with npz:
            meta = _read_meta(path, npz)
            arrays = {}
            for key in npz.files:
                if key == "metadata":
                    continue
                try:
                    arrays[key] = npz[key]
                except ValueError as e:
                    raise PolicyFileError(path, f"unreadable array: {e}", key=key) from None
        policy = _build(arrays, meta, path)
    except PolicyFileError:
        raise
    except (ValueError, TypeError, KeyError, IndexError, OverflowError, RecursionError, MemoryError, EOFError,
            OSError, NotImplementedError, UnicodeDecodeError, zipfile.BadZipFile, zlib.error,
            np.linalg.LinAlgError) as e:  # a damaged archive fails inside numpy and zipfile in many ways
        raise PolicyFileError(path, f"not a usable policy file ({type(e).__name__}: {str(e)[:80]})") from None
    _decision_test(policy, path)
    return policy


def _build(arrays: dict, meta: dict, source) -> GPPolicy:
    S = meta["n_support"]
    kern = meta["kernel"]
    try:
        spec = KernelSpec(float(kern["swarm_weight"]), float(kern["other_weight"]),
                          str(kern["mmd_method"]), float(kern["grid_spacing"]))
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(source, f"bad kernel settings: {e}", key="metadata.kernel") from None
    prior_mean = None
    if meta.get("prior_mean") is not None:
        try:
            prior_mean = prior_from_dict(meta["prior_mean"])
        except ValueError as e:
            raise PolicyFileError(source, str(e), key="metadata.prior_mean") from None
    common = dict(kernel=spec, action_scale=float(meta["action_scale"]),
                  max_action=float(meta["max_action"]), metadata=meta)
    if S == 0:
        p = GPPolicy.prior(meta["prior_variance"], meta["noise_variance"],
                           action_scale=common["action_scale"], max_action=common["max_action"], metadata=meta,
                           prior_mean=prior_mean)
        return p
    if meta["bandwidths"] is None:
        raise PolicyFileError(source, "missing for a policy with support states", key="metadata.bandwidths")
    try:
        bw = Bandwidths(**{k: meta["bandwidths"][k] for k in ("light", "robots", "action")})
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(source, f"bad bandwidths: {e}", key="metadata.bandwidths") from None
    expect = {"support_light": (S, 2), "support_counts": (S,), "alpha": (S, 2), "chol_zz": (S, S)}
    for key in ("support_light", "support_points", "support_counts", "alpha", "chol_zz"):
        if key not in arrays:
            raise PolicyFileError(source, "missing array", key=key)
        a = arrays[key]
        if a.dtype.kind not in "fiu":
            raise PolicyFileError(source, f"must be numeric, got dtype {a.dtype}", key=key)
        if key in expect and a.shape != expect[key]:
            raise PolicyFileError(source, f"has shape {a.shape}, expected {expect[key]}", key=key)
        if not np.all(np.isfinite(a)):
            raise PolicyFileError(source, "holds NaN or infinite values", key=key)
    pts = arrays["support_points"]
    if pts.ndim != 3 or pts.shape[0] != S or pts.shape[2] != 2:
        raise PolicyFileError(source, f"has shape {pts.shape}, expected ({S}, Nmax, 2)", key="support_points")
    counts = arrays["support_counts"]
    if counts.min() < 1 or counts.max() > pts.shape[1]:
        raise PolicyFileError(source, f"robot counts must be within 1..{pts.shape[1]}", key="support_counts")
    support = StateBatch(arrays["support_light"], SwarmBatch(pts, counts))
    gp = SparseGP(arrays["alpha"].astype(np.float64), arrays["chol_zz"].astype(np.float64),
                  float(meta["prior_variance"]), float(meta["noise_variance"]))
    value = _build_value(arrays, meta, source, bw, spec)
    return GPPolicy(support, gp, bw, **common, value=value, prior_mean=prior_mean)


def _build_value(arrays: dict, meta: dict, source, bw: Bandwidths, spec: KernelSpec) -> ValueFunction | None:
    if not meta.get("has_value"):
        return None
    for key in ValueFunction.ARRAY_KEYS:
        if key not in arrays:
            raise PolicyFileError(source, "missing array (metadata.has_value is true)", key=key)
        a = arrays[key]
        if a.dtype.kind not in "fiu" or not np.all(np.isfinite(a)):
            raise PolicyFileError(source, "must hold finite numbers", key=key)
    K = arrays["value_theta_v"].shape[0] if arrays["value_theta_v"].ndim == 1 else -1
    expect = {"value_light": (K, 2), "value_counts": (K,), "value_actions": (K, 2), "value_theta_q": (K,),
              "value_theta_v": (K,)}
    for key, shape in expect.items():
        if K < 1 or arrays[key].shape != shape:
            raise PolicyFileError(source, f"has shape {arrays[key].shape}, expected {shape}", key=key)
    pts, counts = arrays["value_points"], arrays["value_counts"]
    if pts.ndim != 3 or pts.shape[0] != K or pts.shape[2] != 2:
        raise PolicyFileError(source, f"has shape {pts.shape}, expected ({K}, Nmax, 2)", key="value_points")
    if counts.min() < 1 or counts.max() > pts.shape[1]:
        raise PolicyFileError(source, f"robot counts must be within 1..{pts.shape[1]}", key="value_counts")
    centres = StateBatch(arrays["value_light"].astype(np.float64), SwarmBatch(pts, counts))
    return ValueFunction(centres, arrays["value_actions"].astype(np.float64),
                         arrays["value_theta_q"].astype(np.float64), arrays["value_theta_v"].astype(np.float64),
                         bw, spec)
