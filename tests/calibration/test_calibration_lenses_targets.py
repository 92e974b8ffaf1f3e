"""Lens models, board specs, printed targets, still-image steps and results wired into the config."""
import json

import cv2
import numpy as np
import pytest

from arena import calibfile
from arena.errors import CalibrationFileError, ConfigError
from arena.models import CameraModel
from calibration import files, metrics, wiring
from calibration.boardspec import format_board, parse_board, toml_lines
from calibration.config import BoardConfig, IntrinsicsConfig
from calibration.errors import CalibrationRefused
from calibration.intrinsics import calibrate_from_images, calibrate_intrinsics, views_needed
from calibration.printing import board_target, marker_sheets
from calibration.targets import Board, BoardDetection
from calibration.twin import make_twin
from deploy.cli import main

LENSES = {
    "pinhole": (np.array([-0.22, 0.07, 0.0009, -0.0006, -0.012]), "pinhole"),
    "rational": (np.array([-0.3, 0.1, 0.001, -0.0005, 0.0, 0.05, 0.02, 0.01]), "rational"),
    "fisheye": (np.array([0.03, -0.01, 0.004, -0.001]), "fisheye"),
}


def _camera(lens, w=640, h=480):
    dist, name = LENSES[lens]
    base = CameraModel.overhead(1.2, 0.9, w, h, height_m=0.9)
    return CameraModel(base.K, dist, w, h, base.rvec, base.tvec, name)


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_each_lens_round_trips_points(lens, tmp_path):
    cam = _camera(lens)
    xy = np.stack(np.meshgrid(np.linspace(-0.55, 0.55, 9), np.linspace(-0.4, 0.4, 7)), -1).reshape(-1, 2)
    for z in (0.0, 0.034):
        px = cam.project(np.c_[xy, np.full(len(xy), z)])
        assert np.all((px > 0) & (px < [cam.width, cam.height]))
        assert np.allclose(cam.pixel_to_table(px, z=z), xy, atol=1e-9)
    px = np.stack(np.meshgrid(np.linspace(0, 639, 11), np.linspace(0, 479, 9)), -1).reshape(-1, 2)
    assert np.allclose(cam.distort(cam.undistort(px)), px, atol=1e-6)
    # The lens is distinct: another model of the same coefficients does not give the same pixels.
    other = CameraModel(cam.K, np.zeros(5), cam.width, cam.height, cam.rvec, cam.tvec)
    assert np.abs(other.project(xy) - cam.project(xy)).max() > 1.0
    back = calibfile.load(calibfile.save(tmp_path / "c.json", cam), "camera")
    assert back.lens == cam.lens and np.allclose(back.project(xy), cam.project(xy))


def test_lens_and_coefficients_are_checked(tmp_path):
    with pytest.raises(ValueError, match="fisheye lens takes 4"):
        CameraModel(np.eye(3), np.zeros(5), 10, 10, np.zeros(3), np.zeros(3), "fisheye")
    assert CameraModel(np.eye(3), np.zeros(8), 10, 10, np.zeros(3), np.zeros(3)).lens == "rational"
    p = calibfile.save(tmp_path / "c.json", _camera("fisheye"))
    d = json.loads(p.read_text())
    d["model"]["lens"] = "tele"
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationFileError, match=r"model.lens.*pinhole, rational, fisheye"):
        calibfile.load(p, "camera")


def test_board_spec_parses_prints_and_names_errors():
    b = parse_board("charuco:5x7:40mm:20mm:DICT_6X6_250:legacy")
    assert (b.type, b.cols, b.rows, b.square, b.marker, b.dictionary, b.legacy) == \
        ("charuco", 5, 7, 0.04, 0.02, "DICT_6X6_250", True)
    assert parse_board(format_board(b)) == b
    c = parse_board("chessboard:9x6:2.5cm")
    assert (c.cols, c.rows, c.square) == (9, 6, pytest.approx(0.025)) and format_board(c) == "chessboard:9x6:25mm"
    assert 'type = "charuco"' in toml_lines(b) and "legacy = true" in toml_lines(b)
    for bad, match in [("chessboard:9x6:25", "needs a unit"), ("charuco:5x7:20mm:40mm", "smaller than the square"),
                       ("circles:4x11:20mm", "neither chessboard nor charuco"), ("chessboard:6x6:20mm", "square"),
                       ("charuco:5x7:40mm:20mm:DICT_9X9", "neither an ArUco dictionary")]:
        with pytest.raises(ConfigError, match=match):
            parse_board(bad)


def _synthetic_views(cam, board_cols, board_rows, square, n, rng, z=0.32, spread=(0.1, 0.07)):
    """Board corners projected through ``cam`` at n poses (no rendering), with 0.05 px noise;
    corners off the image are left out, as a ChArUco detection would."""
    obj = np.zeros((board_cols * board_rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:board_cols, 0:board_rows].T.reshape(-1, 2) * square
    dets = []
    for k in range(n):
        rv = np.array([0.35 * np.cos(2.1 * k), 0.35 * np.sin(2.1 * k), 0.3 * k])
        centre = obj.mean(0)
        R = cv2.Rodrigues(rv)[0]
        # Spread out to the image rim, where lenses differ.
        tv = np.array([spread[0] * np.cos(1.3 * k), spread[1] * np.sin(1.3 * k), z]) - R @ centre
        img = cam.with_pose(rv, tv).project(obj) + rng.normal(0, 0.05, (len(obj), 2))
        keep = np.all((img > 2) & (img < [cam.width - 3, cam.height - 3]), axis=1)
        dets.append(BoardDetection(obj[keep], img[keep].astype(np.float32)))
    return dets


def test_views_needed_follow_the_corners_a_view_carries():
    cfg = IntrinsicsConfig()
    assert views_needed(cfg, [54] * 10) == 4          # a 9x6 chessboard: 216 corners in 4 views
    assert views_needed(cfg, [24] * 10) == 9          # a small ChArUco board seen whole
    assert views_needed(IntrinsicsConfig(min_views=6), [70] * 10) == 6
    cam = CameraModel(np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]), np.array([-0.1, 0.02, 0, 0, 0]),
                      640, 480, np.zeros(3), np.zeros(3))
    rng = np.random.default_rng(1)
    # Four views of a large ChArUco board (9x7 = 63 inner corners) are enough.
    r = calibrate_intrinsics(_synthetic_views(cam, 9, 7, 0.03, 4, rng, z=0.5, spread=(0.06, 0.05)), 640, 480, IntrinsicsConfig(lens="pinhole"))
    assert sum(v.used for v in r.views) == 4 and metrics.focal_error_pct(cam, r.camera) < 0.5
    # Three views of it are not, and the refusal names the board, not a key to raise.
    with pytest.raises(CalibrationRefused, match=r"ChArUco board charuco:10x8.*found in 3 of 3 views; 4 are needed"):
        calibrate_intrinsics(_synthetic_views(cam, 9, 7, 0.03, 3, rng, z=0.5), 640, 480,
                             board=Board(parse_board("charuco:10x8:30mm:20mm")).description)


def test_auto_lens_picks_fisheye_for_a_fisheye_and_pinhole_for_a_pinhole():
    rng = np.random.default_rng(2)
    # A 120-degree lens: r = f theta reaches the image edge at 61 degrees off axis.
    fish = CameraModel(np.array([[300.0, 0, 319.5], [0, 300, 239.5], [0, 0, 1]]), LENSES["fisheye"][0], 640, 480,
                       np.zeros(3), np.zeros(3), "fisheye")
    r = calibrate_intrinsics(_synthetic_views(fish, 9, 6, 0.03, 10, rng, z=0.17, spread=(0.13, 0.09)), 640, 480)
    assert r.camera.lens == "fisheye" and set(r.lens_scores) == {"pinhole", "rational", "fisheye"}
    assert metrics.focal_error_pct(fish, r.camera) < 0.5
    assert r.straightness["undistorted_rms_px"] < 0.1 < 1.0 < r.straightness["raw_rms_px"]
    pin = CameraModel(fish.K, np.array([-0.05, 0.01, 0, 0, 0]), 640, 480, np.zeros(3), np.zeros(3))
    assert calibrate_intrinsics(_synthetic_views(pin, 9, 6, 0.03, 10, rng), 640, 480).camera.lens == "pinhole"


def test_a_spec_smaller_than_the_board_warns(arena_cfg, truth):
    board = Board(BoardConfig(cols=9, rows=6, square=0.03))
    tw = make_twin(truth, arena_cfg, seed=11)
    tex, origin, texel = board.texture(square_px=16)
    imgs, _ = tw.board_views(tex, origin, texel, 4)
    views = [(f"v{i}", im) for i, im in enumerate(imgs)]
    warned = []
    spec = Board(parse_board("chessboard:8x6:30mm"))
    try:
        r = calibrate_from_images(views, spec, IntrinsicsConfig(lens="pinhole", min_views=3), warn=warned.append)
        warnings = r.warnings
    except CalibrationRefused as e:
        warnings = [str(e)]
    assert warned and "9x6 inner corners" in warned[0] and "--board chessboard:9x6:30mm" in warned[0]
    assert any("9x6" in w for w in warnings)
    # A ChArUco spec for the chessboard: refused, naming the board searched for and what is there.
    with pytest.raises(CalibrationRefused, match=r"ChArUco board charuco:5x7:40mm:20mm:DICT_4X4_50.*found in 0 of 4 "
                                                 r"views.*plain chessboard with 9x6 inner corners"):
        calibrate_from_images(views, Board(parse_board("charuco:5x7:40mm:20mm")), IntrinsicsConfig())


def _crop_print(png_path, page, dpi, board: BoardConfig):
    """The printed PNG cut to the board with equal margins round its origin, as a twin texture."""
    img = cv2.imread(str(png_path), cv2.IMREAD_GRAYSCALE).astype(np.float32) / 255.0
    px_mm = dpi / 25.4
    ox, oy = page.origin_mm
    sq = board.square * 1000
    # White round the board: the quiet zone of a ChArUco print; a chessboard's origin is a square in.
    pad, n = (sq + 5.0, 1) if board.type == "chessboard" else (min(0.25 * sq, 10.0), 0)
    x0, y0 = int(round((ox - pad) * px_mm)), int(round((oy - pad) * px_mm))
    w = int(round(((board.cols + n) * sq + 2 * pad) * px_mm))
    h = int(round(((board.rows + n) * sq + 2 * pad) * px_mm))
    tex = img[y0:y0 + h, x0:x0 + w]
    return tex, ox * px_mm - x0, 25.4e-3 / dpi


@pytest.mark.slow
def test_printed_target_rendered_through_the_twin_calibrates_to_truth(tmp_path, arena_cfg, truth):
    b = parse_board("chessboard:8x5:30mm")
    dpi = 60
    written, page = board_target(b, tmp_path / "board", dpi=dpi)
    assert [p.suffix for p in written] == [".pdf", ".png"] and written[0].read_bytes()[:4] == b"%PDF"
    # The page is exactly A4 (either way up), in the PDF's points.
    box = [float(v) for v in written[0].read_bytes().split(b"/MediaBox [")[1].split(b"]")[0].split()]
    assert sorted(np.round(np.array(box[2:]) / 72 * 25.4, 1)) == [210.0, 297.0]
    tex, origin, texel = _crop_print(written[1], page, dpi, b)
    tw = make_twin(truth, arena_cfg, seed=13)
    imgs, _ = tw.board_views(tex, origin, texel, 10)
    r = calibrate_from_images([(f"v{i}", im) for i, im in enumerate(imgs)], Board(b),
                              IntrinsicsConfig(lens="pinhole", min_views=6))
    assert sum(v.used for v in r.views) >= 6 and not r.warnings
    # As close as the twin's own board texture gets at this small a camera (test_calibration_intrinsics).
    assert metrics.focal_error_pct(truth.camera, r.camera) < 1.0
    assert r.rms_px < 0.3


@pytest.mark.parametrize("spec", ["charuco:5x7:30mm:20mm:DICT_6X6_250", "charuco:6x8:25mm:18mm:DICT_4X4_50:legacy"])
def test_printed_charuco_boards_are_found_whole_at_their_printed_size(tmp_path, spec):
    b = parse_board(spec)
    dpi = 100
    written, page = board_target(b, tmp_path / "board", dpi=dpi)
    img = cv2.imread(str(written[1]), cv2.IMREAD_GRAYSCALE)
    d = Board(b).detect(img)
    assert d is not None and len(d) == (b.cols - 1) * (b.rows - 1)
    # Each corner is where the board's geometry puts it on the page, to a pixel (0.25 mm).
    mm = (d.image_points + 0.5) * 25.4 / dpi
    assert np.abs(mm - (np.array(page.origin_mm) + d.object_points[:, :2] * 1000)).max() < 0.3
    # With an even number of rows the other layout is another board (with odd rows both are the same).
    if b.rows % 2:
        return
    other = Board(parse_board(spec.replace(":legacy", "") if b.legacy else spec + ":legacy")).detect(img)
    assert other is None or len(other) < len(d) // 2


def test_marker_sheets_and_the_target_command(tmp_path, capsys):
    assert main(["calibrate", "target", "markers", "--out", str(tmp_path), "--dpi", "72", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "[calibration.table]" in out and "{id = 7, x = -0.5200, y = 0.0000}" in out
    pdf = (tmp_path / "table_markers.pdf").read_bytes()
    assert pdf.count(b"/Type /Page\n") + pdf.count(b"/Type /Page ") >= 2 or pdf.count(b"/Page") >= 3
    sheet = cv2.imread(str(tmp_path / "table_markers_p2.png"), cv2.IMREAD_GRAYSCALE)
    found = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)).detectMarkers(sheet)[1]
    assert found is not None and set(found.ravel()) >= {0, 1}
    cfg = tmp_path / "arena.toml"
    cfg.write_text("# the lab's arena\n[table]\nwidth = 1.2  # m\nheight = 0.9\n")
    assert main(["calibrate", "target", "--board", "chessboard:7x5:25mm", "--out", str(tmp_path), "--dpi", "72",
                 "--update-config", str(cfg), "--quiet"]) == 0
    assert 'type = "chessboard"' in capsys.readouterr().out
    text = cfg.read_text()
    assert text.startswith("# the lab's arena") and "width = 1.2  # m" in text and "cols = 7" in text
    assert (tmp_path / "target_chessboard_7x5_25mm.pdf").exists()
    assert main(["calibrate", "target", "--board", "chessboard:30x20:30mm", "--out", str(tmp_path)]) == 2
    assert "Use a larger paper or --paper fit" in capsys.readouterr().err


def test_files_keep_the_previous_version_and_wire_into_the_config(tmp_path):
    cam = _camera("pinhole")
    p = files.save(tmp_path / "camera_intrinsics.json", cam, extra={"source": files.source(["a.jpg"], tmp_path)})
    doc = calibfile.load_document(p, "camera")
    assert doc["extra"]["source"]["opencv"] == cv2.__version__ and doc["extra"]["source"]["images"] == ["a.jpg"]
    files.save(p, cam.ideal())
    prev = list((tmp_path / "previous").glob("camera_intrinsics.*.json"))
    assert len(prev) == 1 and calibfile.load(prev[0]).lens == "pinhole"
    assert np.allclose(calibfile.load(prev[0]).dist, cam.dist)
    cfg = tmp_path / "arena.toml"
    cfg.write_text('# arena\n[camera]\nwidth = 640   # px\n\n[light_driver]\nbackend = "can"  # the lamp\n')
    wiring.set_file(cfg, "camera", "calibration", tmp_path / "cal" / "camera.json")
    wiring.set_file(cfg, "light_driver.projector", "map", tmp_path / "cal" / "projector.json")
    wiring.set_file(cfg, wiring.lamp_section(cfg), "lamp", tmp_path / "cal" / "lamp.json")
    text = cfg.read_text()
    assert "width = 640   # px" in text and 'backend = "can"  # the lamp' in text
    assert 'calibration = "cal/camera.json"' in text and 'map = "cal/projector.json"' in text
    assert "[light_driver.can]" in text and 'lamp = "cal/lamp.json"' in text
    assert list((tmp_path / "previous").glob("arena.*.toml"))
    with pytest.raises(CalibrationFileError, match=r"no such file; run `kbarena calibrate camera` first"):
        files.load_posed_camera(tmp_path / "nothing" / "camera.json")


@pytest.mark.slow
def test_projector_from_saved_photos_matches_the_live_procedure(tmp_path, arena_cfg, ccfg, truth, table_pts):
    from calibration.pipeline import projector_step
    from calibration.projector import marker_pattern

    cal = tmp_path / "cal"
    cam = truth.camera
    files.save_posed_camera(cal / "camera.json", cam, {"table": cam.homography(0.0)}, {}, {})
    live_twin = make_twin(truth, arena_cfg, seed=21)
    live = projector_step(cam, live_twin.show, live_twin.grab, ccfg, tmp_path / "live", 1.2, 0.9).result
    # The lab's way: write the pattern, show that file, take photos, calibrate from them.
    assert main(["calibrate", "projector", "--out", str(cal), "--write-pattern", "--quiet"]) == 0
    shown = cv2.imread(str(cal / "projector_pattern.png"), cv2.IMREAD_GRAYSCALE)
    assert (shown == marker_pattern(ccfg.projector).image).all()
    photo_twin = make_twin(truth, arena_cfg, seed=21)
    photo_twin.show(shown)
    photos = []
    for k in range(2):
        photos += ["--image", str(tmp_path / f"photo{k}.png")]
        cv2.imwrite(photos[-1], photo_twin.grab())
    cfg = tmp_path / "arena.toml"
    cfg.write_text("# arena\n[calibration]\noutput_dir = \"cal\"\n")
    assert main(["calibrate", "projector", "--config", str(cfg), *photos, "--update-config", str(cfg),
                 "--quiet"]) == 0
    doc = calibfile.load_document(cal / "projector.json", "projector")
    still = calibfile.load(cal / "projector.json", "projector")
    assert metrics.projector_error_mm(live.projector, still, table_pts) < 0.01
    assert metrics.projector_error_mm(truth.projector, still, table_pts) < 1.0
    assert doc["extra"]["source"]["images"][0].endswith("photo0.png")
    assert 'map = "cal/projector.json"' in cfg.read_text()
    # A pattern file that is not the configured pattern is refused by name.
    cv2.imwrite(str(cal / "projector_pattern.png"), np.zeros((10, 10), np.uint8))
    assert main(["calibrate", "projector", "--config", str(cfg), *photos]) == 2


def test_missing_camera_file_says_what_to_run(tmp_path, capsys):
    assert main(["calibrate", "projector", "--out", str(tmp_path), "--twin"]) == 2
    err = capsys.readouterr().err
    assert "camera.json: no such file; run `kbarena calibrate camera` first" in err and err.count("\n") == 1


def test_the_twin_camera_renders_through_a_fisheye_lens():
    from sim.camera import SyntheticCamera

    fish = _camera("fisheye")
    cam = SyntheticCamera(fish)
    assert cam.model.lens == "fisheye"
    tex = np.zeros((41, 41), np.float32)
    tex[15:26, 15:26] = 1.0
    for x, y in [(0.0, 0.0), (0.45, 0.3), (-0.5, -0.35)]:
        s = 0.001  # 1 mm a texel: an 11 mm white square centred on (x, y)
        T = np.array([[s, 0, x - 20 * s], [0, -s, y + 20 * s], [0, 0, 1.0]])
        img, cov = cam.render_plane(tex, T)
        v, u = np.mgrid[0:img.shape[0], 0:img.shape[1]]
        w = img * cov
        c = np.array([(u * w).sum(), (v * w).sum()]) / w.sum()
        assert np.linalg.norm(c - fish.project([[x, y, 0.0]])[0]) < 0.1
        # ... and nowhere near where the same camera without the lens puts it.
        if x:
            assert np.linalg.norm(c - fish.ideal().project([[x, y, 0.0]])[0]) > 5


@pytest.mark.slow
def test_lamp_from_photos_named_by_pan_and_tilt_matches_the_live_sweep(tmp_path, truth, table_pts):
    from arena.config import load_config
    from arena.models import LampModel
    from calibration.config import calibration_config
    from calibration.pipeline import lamp_step

    cfg_path = tmp_path / "arena.toml"
    cfg_path.write_text('[calibration]\noutput_dir = "cal"\n[calibration.lamp]\npan = [150.0, 270.0, 390.0]\n'
                        'tilt = [139.0, 145.0, 151.0]\nmin_spots = 6\n[light_driver]\nbackend = "can"\n')
    cfg = load_config(cfg_path)
    ccfg = calibration_config(cfg)
    cam = truth.camera
    files.save_posed_camera(tmp_path / "cal" / "camera.json", cam, {"table": cam.homography(0.0)}, {}, {})
    nominal = LampModel(position=[0.0, 0.0, ccfg.lamp.height_guess])
    live_twin = make_twin(truth, cfg, seed=31)
    live = lamp_step(cam, live_twin.set_lamp, live_twin.grab, ccfg, tmp_path / "live", 1.2, 0.9,
                     nominal=nominal).result
    assert main(["calibrate", "lamp", "--config", str(cfg_path), "--write-sweep", "--quiet"]) == 0
    rows = (tmp_path / "cal" / "lamp_sweep.csv").read_text().splitlines()[1:]
    photos = tmp_path / "photos"
    photos.mkdir()
    twin = make_twin(truth, cfg, seed=31)
    for row in rows:
        pan, tilt, name = row.split(",")
        on = not name.startswith("dark")
        twin.set_lamp(float(pan), float(tilt), on)
        cv2.imwrite(str(photos / (name.split()[0].replace(".jpg", ".png"))), twin.grab())
    assert main(["calibrate", "lamp", "--config", str(cfg_path), "--images", str(photos),
                 "--update-config", str(cfg_path), "--quiet"]) == 0
    still = calibfile.load(tmp_path / "cal" / "lamp.json", "lamp")
    assert metrics.lamp_error_mm(live.lamp, still, table_pts) < 0.05
    assert metrics.lamp_error_mm(truth.lamp, still, table_pts) < 5.0
    assert "[light_driver.can]" in cfg_path.read_text() and 'lamp = "cal/lamp.json"' in cfg_path.read_text()


def test_libjpeg_warnings_are_silenced_by_quiet(tmp_path, capfd):
    from calibration.sources import read_image

    ok, buf = cv2.imencode(".jpg", (np.random.default_rng(0).random((32, 32)) * 255).astype(np.uint8))
    b = buf.tobytes()
    (tmp_path / "odd.jpg").write_bytes(b[:-2] + b"\x00\x00\x00" + b[-2:])  # stray bytes before the end marker
    read_image(tmp_path / "odd.jpg")
    assert "Corrupt JPEG data" in capfd.readouterr().err
    assert read_image(tmp_path / "odd.jpg", quiet=True).shape == (32, 32)
    assert capfd.readouterr().err == ""


def test_a_fisheye_calibration_reaches_the_tracker_and_the_renderer(tmp_path):
    from arena.camera_config import camera_model_from_config
    from arena.config import load_config
    from sim.camera import SyntheticCamera
    from vision.config import camera_model

    fish = _camera("fisheye")
    files.save_posed_camera(tmp_path / "cal" / "camera.json", fish, {"table": fish.homography(0.0)}, {}, {})
    cfg_path = tmp_path / "arena.toml"
    cfg_path.write_text("[camera]\nwidth = 640\nheight = 480\n")
    wiring.set_file(cfg_path, "camera", "calibration", tmp_path / "cal" / "camera.json")
    cfg = load_config(cfg_path)
    px = fish.project([[0.4, -0.3, 0.034]])
    for cam in (camera_model_from_config(cfg), camera_model(cfg), SyntheticCamera.from_config(cfg).model):
        assert cam.lens == "fisheye"
        assert np.allclose(cam.pixel_to_table(px, z=0.034), [[0.4, -0.3]], atol=1e-9)
