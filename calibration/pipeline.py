"""One function per calibration step: run it, write the file and the PNG report.

Each takes its frames and hardware as callables, so the CLI, the bench and the
tests drive the same code against the twin or the hardware.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from arena import calibfile
from arena.models import CameraModel, LampModel

from . import files, report
from .config import CalibrationConfig, MarkerPosition
from .errors import CalibrationRefused
from .intrinsics import IntrinsicsResult, calibrate_from_images
from .lamp import LampResult, fit_lamp, sweep
from .projector import ProjectorResult, calibrate_projector
from .table import TableResult, average_detections, calibrate_table, detect_markers
from .targets import Board

Progress = Callable[[str], None]


@dataclass
class StepOutput:
    result: object
    file: Path
    report: Path
    summary: str


def _report_path(out_dir: Path, name: str) -> Path:
    return out_dir / f"{name}_report.png"


def camera_step(images: Iterable[tuple[str, np.ndarray]], ccfg: CalibrationConfig, out_dir: Path,
                progress: Progress = lambda s: None, warn: Progress | None = None,
                folder: str | Path | None = None) -> StepOutput:
    from .boardspec import format_board

    board = Board(ccfg.board)
    r: IntrinsicsResult = calibrate_from_images(images, board, ccfg.intrinsics, progress, warn)
    used = sum(v.used for v in r.views)
    dropped = [v.name for v in r.views if not v.used]
    f = files.save(out_dir / files.INTRINSICS, r.camera, residuals=r.residuals(),
                   extra={"pose": False, "board": asdict(ccfg.board), "board_spec": format_board(ccfg.board),
                          "source": files.source([v.name for v in r.views], folder)})
    c = r.camera
    lens = f"lens {c.lens}" + (" (chosen by held-out error)" if r.lens_scores else "")
    st = r.straightness
    summary = (f"camera: {lens}, rms {r.rms_px:.3f} px over {used} views ({len(dropped)} dropped), "
               f"f = {c.K[0, 0]:.1f}/{c.K[1, 1]:.1f} px, c = ({c.K[0, 2]:.1f}, {c.K[1, 2]:.1f}); "
               + (f"straight lines within {st['undistorted_max_px']:.2f} px after undistortion "
                  f"({st['raw_max_px']:.1f} px before); " if st else "")
               + r.coverage.message
               + (f"; {len(r.warnings)} warning(s) about the board" if r.warnings else ""))
    rep = report.intrinsics_report(_report_path(out_dir, "camera"), r, summary)
    return StepOutput(r, f, rep, summary)


def table_step(intrinsics: CameraModel, frames: Sequence[np.ndarray], markers: Sequence[MarkerPosition],
               ccfg: CalibrationConfig, out_dir: Path, table_w: float, table_h: float,
               progress: Progress = lambda s: None, images: Sequence[str] | None = None) -> StepOutput:
    dets = []
    for i, fr in enumerate(frames):
        d = detect_markers(fr, ccfg.table.dictionary)
        progress(f"frame {i + 1}/{len(frames)}: markers {sorted(d)}")
        dets.append(d)
    rep_path = _report_path(out_dir, "table")
    try:
        r: TableResult = calibrate_table(intrinsics, average_detections(dets), markers, ccfg.table,
                                         ccfg.robot_height)
    except CalibrationRefused as e:
        if e.result is not None:
            _table_report(rep_path, e.result, table_w, table_h, f"REFUSED: {e}")
        raise
    heights = r.heights
    src = files.source(images)
    # The posed camera and its table map belong together: both or neither.
    f, _ = files.write({
        out_dir / files.CAMERA: files.posed_camera_document(r.camera, heights, r.residuals(),
                                                            {str(k): list(v) for k, v in r.marker_xy.items()}, src),
        out_dir / files.TABLE: calibfile.dumps(heights["table"], residuals=r.residuals(),
                                               extra={"robot": heights["robot"].to_dict(), "source": src}),
    })
    c = r.camera.center
    summary = (f"table: {len(r.seen)} markers, residual rms {r.rms_mm:.2f} mm, max {r.max_mm:.2f} mm; "
               f"camera at ({c[0]:+.3f}, {c[1]:+.3f}, {c[2]:.3f}) m"
               + (f"; not seen: {r.missing}" if r.missing else ""))
    rep = _table_report(rep_path, r, table_w, table_h, summary)
    return StepOutput(r, f, rep, summary)


def _table_report(path, r: TableResult, table_w, table_h, summary):
    ids = sorted(r.marker_xy)
    xy = np.array([r.marker_xy[k] for k in ids])
    res = np.array([r.seen_xy[k] for k in ids]) - xy
    return report.table_residuals(path, "camera over the table (markers)", table_w, table_h, xy, res, summary,
                                  labels=[f"id {k}" for k in ids])


def projector_step(camera: CameraModel, show, grab, ccfg: CalibrationConfig, out_dir: Path, table_w: float,
                   table_h: float, wait: Callable[[], None] = lambda: None,
                   progress: Progress = lambda s: None, images: Sequence[str] | None = None,
                   frames: int = 2) -> StepOutput:
    rep_path = _report_path(out_dir, "projector")
    try:
        r: ProjectorResult = calibrate_projector(camera, show, grab, ccfg.projector, wait=wait, progress=progress,
                                                 frames=frames)
    except CalibrationRefused as e:
        if e.result is not None:
            report.table_residuals(rep_path, "projector", table_w, table_h, e.result.table_xy, e.result.residual_xy,
                                   f"REFUSED: {e}")
        raise
    f = files.save(out_dir / files.PROJECTOR, r.projector, residuals=r.residuals(),
                   extra={"source": files.source(images)})
    summary = (f"projector: {r.markers_seen}/{r.markers_shown} markers, residual rms {r.rms_mm:.2f} mm, "
               f"max {r.max_mm:.2f} mm, {r.projector.pixels_per_metre() / 1000:.2f} px/mm at the centre")
    rep = report.table_residuals(rep_path, "projector -> table", table_w, table_h, r.table_xy, r.residual_xy, summary)
    return StepOutput(r, f, rep, summary)


def lamp_step(camera: CameraModel, set_pan_tilt, grab, ccfg: CalibrationConfig, out_dir: Path, table_w: float,
              table_h: float, nominal: LampModel | None = None, wait: Callable[[], None] = lambda: None,
              progress: Progress = lambda s: None, observations=None,
              images: Sequence[str] | None = None) -> StepOutput:
    """A lamp sweep (or, with ``observations``, spots found in saved photos) -> lamp.json + report."""
    obs = observations if observations is not None else sweep(set_pan_tilt, grab, camera, ccfg.lamp.pan,
                                                              ccfg.lamp.tilt, wait=wait, progress=progress)
    rep_path = _report_path(out_dir, "lamp")
    try:
        r: LampResult = fit_lamp(obs, ccfg.lamp, nominal)
    except CalibrationRefused as e:
        if e.result is not None:
            seen = [o for o in e.result.observations if o.xy is not None]
            report.table_residuals(rep_path, "pan-tilt lamp", table_w, table_h, np.array([o.xy for o in seen]),
                                   e.result.residual_xy, f"REFUSED: {e}")
        raise
    f = files.save(out_dir / files.LAMP, r.lamp, residuals=r.residuals(), extra={"source": files.source(images)})
    L = r.lamp
    seen = [o for o in r.observations if o.xy is not None]
    summary = (f"lamp: {len(seen)}/{len(r.observations)} spots, residual rms {r.rms_mm:.2f} mm, max {r.max_mm:.2f} mm; "
               f"at ({L.position[0]:+.3f}, {L.position[1]:+.3f}, {L.position[2]:.3f}) m, "
               f"tilt zero {L.tilt_offset_deg:.2f} deg, scales {L.pan_scale:.4f}/{L.tilt_scale:.4f}")
    rep = report.table_residuals(rep_path, "pan-tilt lamp", table_w, table_h, np.array([o.xy for o in seen]),
                                 r.residual_xy, summary)
    return StepOutput(r, f, rep, summary)
