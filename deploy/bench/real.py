"""The detector on real overhead Kilobot images with hand-checked labels,
side by side with a plain ``cv2.HoughCircles`` given the same robot radius.

Images and labels live outside the repository, in ``shared/reference/real/``
beside the checkout (``<repo>/../shared``; ``--dir`` or ``KBARENA_REAL_DIR``
to point elsewhere). Per image: recall and precision (a detection counts
when it lies within half a robot radius of a label; one detection per
label), median and 95th-percentile centre error in pixels. Labels marked
``unsure`` (robots cut by the image edge) are never counted as missed, and a
detection on one is no false one. ``track``: the same figures for what
``kbarena track`` finds on a plain video of the image (radius estimated,
no calibration). Goals: recall >= 0.99, precision >= 0.99,
median <= 1.5 px on every image, never below Hough's recall.

``--variants``: the same three detectors on each image made worse or
different the ways other cameras differ (:data:`VARIANTS`: scaled down and
up, hard JPEG, defocus, half the light, sensor noise, turned a quarter, grey),
labels carried along; ``variants_min`` is each detector's lowest recall and
precision over the images, variant by variant. Three pictures are a small
set: this shows how far from them the detector still holds.
"""
from __future__ import annotations

import csv
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def add_arguments(parser):
    parser.add_argument("--dir", type=Path, default=None,
                        help="folder of real images (NAME.png + NAME.csv); default: <repo>/../shared/reference/real")
    parser.add_argument("--estimate-radius", action="store_true",
                        help="let the project's detector estimate the robot radius itself (Hough keeps the labels')")
    parser.add_argument("--variants", action="store_true",
                        help="also score every image scaled, compressed, blurred, darkened, noisy, turned and grey "
                             "(see VARIANTS)")
    parser.add_argument("--no-track", action="store_true",
                        help="skip the 'track' figures: what `kbarena track` on a plain video of the image finds, "
                             "with the radius it estimates")


@dataclass
class RealImage:
    name: str
    path: Path
    xy: np.ndarray        # (N, 2) labelled centres, pixels (origin at the top-left pixel corner)
    r: np.ndarray         # (N,) labelled radii, pixels
    sure: np.ndarray      # (N,) bool

    @property
    def radius_px(self) -> float:
        return float(np.median(self.r))

    def image(self):
        import cv2
        img = cv2.imread(str(self.path), cv2.IMREAD_COLOR)
        if img is None:
            raise OSError(f"{self.path}: not a readable image")
        return img


# name -> (kind, amount): how other cameras and lenses differ from these.
VARIANTS = {
    "half_size": ("scale", 0.5), "double_size": ("scale", 2.0), "jpeg_q15": ("jpeg", 15),
    "defocus_2px": ("blur", 2.0), "half_light": ("gain", 0.5), "noise_8": ("noise", 8.0),
    "quarter_turn": ("rot90", None), "grey": ("grey", None),
}


def variant(img: np.ndarray, im: RealImage, name: str) -> tuple[np.ndarray, RealImage]:
    """The image changed as :data:`VARIANTS` ``name`` says, with its labels
    carried along (the labels' origin is the top-left pixel corner, so a
    scale multiplies them)."""
    import cv2
    kind, a = VARIANTS[name]
    xy, r = im.xy, im.r
    if kind == "scale":
        h, w = img.shape[:2]
        size = (max(1, int(round(w * a))), max(1, int(round(h * a))))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA if a < 1 else cv2.INTER_CUBIC)
        xy, r = xy * (size[0] / w, size[1] / h), r * a
    elif kind == "jpeg":
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(a)])
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    elif kind == "blur":
        img = cv2.GaussianBlur(img, (0, 0), a)
    elif kind == "gain":
        img = cv2.convertScaleAbs(img, alpha=a)
    elif kind == "noise":
        n = np.random.default_rng(0).normal(0.0, a, img.shape)
        img = np.clip(img + n, 0, 255).astype(np.uint8)
    elif kind == "rot90":
        h = img.shape[0]
        img = np.ascontiguousarray(np.rot90(img, -1))     # clockwise: (x, y) -> (h - y, x)
        xy = np.c_[h - xy[:, 1], xy[:, 0]]
    elif kind == "grey":
        img = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    return img, RealImage(f"{im.name}/{name}", im.path, xy, r, im.sure)


def _entry(img: np.ndarray, im: RealImage, radius_px: float | None, with_track: bool) -> dict:
    entry = {"project": score(project(img, radius_px), im), "hough": score(hough(img, im.radius_px), im)}
    if with_track:
        uv, rad = track(img)
        entry["track"] = {**score(uv, im), "radius_px": round(float(rad), 2)}
    return entry


def _repo_root() -> Path:
    return Path(__file__).resolve().parents[2]


def real_dir(explicit: Path | None = None) -> Path | None:
    """The folder of real images: ``explicit``, else ``KBARENA_REAL_DIR``,
    else ``shared/reference/real`` beside the checkout (for a git worktree,
    beside its main checkout too). None when there is none."""
    if explicit is not None:
        return Path(explicit)
    env = os.environ.get("KBARENA_REAL_DIR")
    if env:
        return Path(env)
    root = _repo_root()
    cands = [root.parent / "shared" / "reference" / "real"]
    git = root / ".git"
    if git.is_file():
        # A worktree: ".git" names <main>/.git/worktrees/<name>.
        text = git.read_text().strip()
        if text.startswith("gitdir:"):
            gd = Path(text.split(":", 1)[1].strip())
            main = gd.parent.parent.parent if gd.parent.name == "worktrees" else None
            if main is not None:
                cands.append(main.parent / "shared" / "reference" / "real")
    for c in cands:
        if c.is_dir():
            return c
    return None


def load_set(folder: Path) -> list[RealImage]:
    """Every NAME.png with a NAME.csv (x_px, y_px, r_px, confidence) in ``folder``."""
    out = []
    for png in sorted(Path(folder).glob("*.png")):
        lab = png.with_suffix(".csv")
        if not lab.exists():
            continue
        rows = list(csv.DictReader(lab.open()))
        try:
            xy = np.array([[float(r["x_px"]), float(r["y_px"])] for r in rows]).reshape(-1, 2)
            rr = np.array([float(r["r_px"]) for r in rows])
            sure = np.array([r.get("confidence", "sure").strip() != "unsure" for r in rows])
        except (KeyError, ValueError) as e:
            raise ValueError(f"{lab}: bad label row ({e})") from None
        out.append(RealImage(png.stem, png, xy, rr, sure))
    return out


def score(found_uv: np.ndarray, img: RealImage) -> dict:
    """Recall, precision, median and p95 error (px) of detections against labels.

    ``found_uv`` in pixel-centre coordinates (pixel centres at integers); the
    labels' origin is the top-left pixel corner, hence the half pixel."""
    from scipy.optimize import linear_sum_assignment
    found = np.asarray(found_uv, float).reshape(-1, 2) + 0.5
    tol = 0.5 * img.radius_px
    n_sure = int(img.sure.sum())
    if len(found) and len(img.xy):
        d = np.linalg.norm(img.xy[:, None] - found[None], axis=2)
        r, c = linear_sum_assignment(np.where(d < tol, d, 1e6))
        ok = d[r, c] < tol
        r, c, err = r[ok], c[ok], d[r[ok], c[ok]]
    else:
        r = c = np.zeros(0, int)
        err = np.zeros(0)
    tp_sure = int(img.sure[r].sum())
    fp = len(found) - len(r)
    sure_err = err[img.sure[r]]
    return {"recall": round(tp_sure / max(n_sure, 1), 4),
            "precision": round(len(r) / max(len(r) + fp, 1), 4),
            "median_px": round(float(np.median(sure_err)), 3) if len(sure_err) else None,
            "p95_px": round(float(np.percentile(sure_err, 95)), 3) if len(sure_err) else None}


def hough(image: np.ndarray, radius_px: float) -> np.ndarray:
    """``cv2.HoughCircles`` with parameters set from the robot radius alone,
    as a user would guess them: centres (N, 2), pixel centres at integers."""
    import cv2
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    grey = cv2.medianBlur(grey, 5 if radius_px >= 10 else 3)
    c = cv2.HoughCircles(grey, cv2.HOUGH_GRADIENT, dp=1, minDist=1.5 * radius_px, param1=80,
                         param2=max(8.0, 0.6 * radius_px), minRadius=int(0.8 * radius_px),
                         maxRadius=int(np.ceil(1.2 * radius_px)))
    return np.zeros((0, 2)) if c is None else c[0, :, :2].astype(float)


def project(image: np.ndarray, radius_px: float | None) -> np.ndarray:
    from vision.robots import estimate_radius, locate
    if radius_px is None:
        radius_px = estimate_radius([image]).radius_px
    return locate(image, radius_px).uv


def track(image: np.ndarray) -> tuple[np.ndarray, float]:
    """What ``kbarena track`` on a plain video of this still finds: the robot
    radius estimated from the frames, then the tracker (no calibration) over
    three frames. Centres (N, 2) of the last frame, pixel centres at
    integers, and the estimated radius in pixels."""
    from vision.robots import estimate_radius
    from vision.sources import Frame

    from ..commands.track import video_pipeline
    h, w = image.shape[:2]
    r = estimate_radius([image] * 3).radius_px
    if not np.isfinite(r):
        return np.zeros((0, 2)), r
    _, pipe = video_pipeline(None, w, h, r)
    for k in range(3):
        pipe.process(Frame(image, k / 15.0, k))
    d = pipe.last_detections
    if d is None or not len(d):
        return np.zeros((0, 2)), r
    s = pipe.ref_scale
    return d.uv * s + (s - 1) / 2.0, r


def run(args) -> dict:
    import cv2
    cv2.setNumThreads(1)
    folder = real_dir(args.dir)
    if folder is None or not folder.is_dir():
        from arena.errors import ConfigError
        raise ConfigError(str(folder) if folder else "shared/reference/real", None,
                          "no folder of real images (give --dir or set KBARENA_REAL_DIR)")
    out = {"images": {}}
    if args.variants:
        out["variants"] = {}
    for im in load_set(folder):
        sys.stderr.write(f"bench real: {im.name}\n")
        img = im.image()
        out["images"][im.name] = _entry(img, im, None if args.estimate_radius else im.radius_px, not args.no_track)
        if args.variants:
            out["variants"][im.name] = {}
            for name in VARIANTS:
                sys.stderr.write(f"bench real: {im.name} {name}\n")
                vimg, vim = variant(img, im, name)
                out["variants"][im.name][name] = _entry(vimg, vim, None if args.estimate_radius else vim.radius_px,
                                                        not args.no_track)
    if args.variants:
        out["variants_min"] = {
            name: {det: {m: min(v[name][det][m] for v in out["variants"].values()) for m in ("recall", "precision")}
                   for det in next(iter(out["variants"].values()))[name]}
            for name in VARIANTS}
    return out
