"""PNG reports: residuals drawn where they occur, so a bad corner of the table shows."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    fig.suptitle(f"{title}\n{summary}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def intrinsics_report(path: str | Path, result, summary: str) -> Path:
    """Left: error per view (kept / dropped); right: corner residuals over the image and empty cells."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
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
    fig.suptitle(f"camera intrinsics\n{summary}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
