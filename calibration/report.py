"""PNG reports: residuals drawn where they occur, so a bad corner of the table shows."""
from __future__ import annotations

import io
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import cv2  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from arena.atomic import atomic_write  # noqa: E402


def _title(fig, title: str, summary: str, width_chars: int) -> None:
    """A suptitle wrapped to the figure, so a long summary is never cut at the edges."""
    lines = [title] + textwrap.wrap(summary, width_chars)
    fig.suptitle("\n".join(lines), fontsize=9)


def _save(fig, path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return atomic_write(Path(path), buf.getvalue())


def _table_outline(ax, table_w, table_h):
    ax.add_patch(plt.Rectangle((-table_w / 2, -table_h / 2), table_w, table_h, fill=False, lw=1.5, color="0.3"))
    ax.set_xlim(-table_w / 2 * 1.1, table_w / 2 * 1.1)
    ax.set_ylim(-table_h / 2 * 1.1, table_h / 2 * 1.1)
    ax.set_aspect("equal")
    ax.set_xlabel("table x (m)")
    ax.set_ylabel("table y (m)")


def table_residuals(path: str | Path, title: str, table_w: float, table_h: float, xy: np.ndarray,
                    residual: np.ndarray, summary: str, labels=None) -> Path:
    """Left: residual arrows over the table (scaled up); right: error in mm by position."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    res = np.asarray(residual, float).reshape(-1, 2)
    mm = np.linalg.norm(res, axis=1) * 1000.0
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    _table_outline(a1, table_w, table_h)
    scale = 0.1 * table_w / max(float(mm.max()) / 1000.0, 1e-6) if len(mm) else 1.0
    a1.quiver(xy[:, 0], xy[:, 1], res[:, 0] * scale, res[:, 1] * scale, mm, angles="xy", scale_units="xy",
              scale=1.0, cmap="viridis", width=0.004)
    a1.scatter(xy[:, 0], xy[:, 1], s=12, c="k")
    if labels is not None:
        for (x, y), lab, e in zip(xy, labels, mm):
            a1.annotate(f"{lab}: {e:.2f} mm", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    a1.set_title(f"residuals (arrows x{scale:.0f})")
    _table_outline(a2, table_w, table_h)
    sc = a2.scatter(xy[:, 0], xy[:, 1], c=mm, s=40, cmap="magma_r", vmin=0)
    fig.colorbar(sc, ax=a2, label="error (mm)")
    a2.set_title("error by position")
    _title(fig, title, summary, 150)
    return _save(fig, path)


def undistorted_view(cam, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The image as an ideal pinhole would have taken it; returns it and the pinhole's K.

    The focal length shrinks where needed so that a wide lens still fits
    (edge midpoints stay in the frame).
    """
    h, w = image.shape[:2]
    K = cam.K.copy()
    mids = np.array([[0, (h - 1) / 2], [w - 1, (h - 1) / 2], [(w - 1) / 2, 0], [(w - 1) / 2, h - 1]], float)
    n = np.abs(cam.undistort(mids))
    c = K[:2, 2]
    s = min(1.0, (w - 1 - c[0]) / max(n[:2, 0].max() * K[0, 0], 1e-9),
            (h - 1 - c[1]) / max(n[2:, 1].max() * K[1, 1], 1e-9))
    K[0, 0] *= s
    K[1, 1] *= s
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    nrm = np.stack([(xs - c[0]) / K[0, 0], (ys - c[1]) / K[1, 1]], -1).reshape(-1, 2)
    src = cam.distort(nrm).reshape(h, w, 2).astype(np.float32)
    out = cv2.remap(image, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out, K


def _straight_lines_panel(ax, result) -> None:
    """The view that reaches furthest out, undistorted, with a line through each board row and column."""
    from .intrinsics import board_lines

    name, image, det = result.sample
    cam = result.camera
    und, K = undistorted_view(cam, image)
    ax.imshow(und, cmap="gray", vmin=0, vmax=255)
    u = cam.undistort(det.image_points) @ K[:2, :2].T + K[:2, 2]
    worst = 0.0
    for idx in board_lines(det.object_points):
        p = u[idx]
        c = p.mean(0)
        _, _, vt = np.linalg.svd(p - c, full_matrices=False)
        t = (p - c) @ vt[0]
        ends = c + np.outer([t.min() - 10, t.max() + 10], vt[0])
        worst = max(worst, float(np.abs((p - c) @ vt[1]).max()))
        ax.plot(ends[:, 0], ends[:, 1], "-", color="tab:cyan", lw=0.6)
    ax.scatter(u[:, 0], u[:, 1], s=2, c="tab:red")
    ax.set_xlim(0, und.shape[1])
    ax.set_ylim(und.shape[0], 0)
    ax.set_title(f"{name} undistorted: rows/columns straight within {worst:.2f} px", fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])


def intrinsics_report(path: str | Path, result, summary: str) -> Path:
    """Error per view (kept / dropped); corner residuals over the image and empty cells; and,
    when a view is at hand, that view undistorted with lines through the board's rows and columns."""
    panels = 3 if getattr(result, "sample", None) is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(6 * panels, 5), constrained_layout=True)
    a1, a2 = axes[0], axes[1]
    names = [v.name for v in result.views]
    vals = [v.rms_px if v.rms_px is not None else 0.0 for v in result.views]
    colours = ["tab:green" if v.used else ("tab:red" if v.rms_px is not None else "0.7") for v in result.views]
    a1.bar(range(len(vals)), vals, color=colours)
    a1.set_xticks(range(len(vals)), names, rotation=70, fontsize=6)
    a1.set_ylabel("reprojection rms (px)")
    a1.set_title("views: green kept, red dropped, grey no board")
    w, h = result.camera.width, result.camera.height
    gy, gx = result.coverage.counts.shape
    for j in range(gy):
        for i in range(gx):
            if result.coverage.counts[j, i] == 0:
                a2.add_patch(plt.Rectangle((i * w / gx, j * h / gy), w / gx, h / gy, color="tab:red", alpha=0.15))
    pts = np.concatenate(result.image_points) if result.image_points else np.zeros((0, 2))
    err = np.concatenate(result.residuals_px) if result.residuals_px else np.zeros((0, 2))
    e = np.linalg.norm(err, axis=1)
    scale = 0.05 * w / max(float(e.max()) if len(e) else 1.0, 1e-6)
    a2.quiver(pts[:, 0], pts[:, 1], err[:, 0] * scale, err[:, 1] * scale, e, angles="xy", scale_units="xy",
              scale=1.0, cmap="viridis", width=0.002)
    a2.set_xlim(0, w)
    a2.set_ylim(h, 0)
    a2.set_aspect("equal")
    a2.set_title(f"corner residuals (arrows x{scale:.0f}); red cells need views")
    if panels == 3:
        _straight_lines_panel(axes[2], result)
    _title(fig, "camera intrinsics", summary, 60 * panels + 30)
    return _save(fig, path)
