"""The detector on real overhead Kilobot images with hand-checked labels.

The images live outside the repository, in ``shared/reference/real/``
beside the checkout; without that folder these tests are skipped with the
reason. Floors sit a little below the figures ``kbarena bench real``
reports, so a regression fails here."""
import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from deploy.bench.real import RealImage, hough, load_set, real_dir, score, track, variant
from vision.robots import estimate_radius, locate

FOLDER = real_dir()
pytestmark = pytest.mark.skipif(FOLDER is None, reason="no shared/reference/real/ folder beside the checkout "
                                                       "(the real Kilobot images are not in the repository)")
IMAGES = load_set(FOLDER) if FOLDER is not None else []
NAMES = [im.name for im in IMAGES]


@pytest.fixture(scope="module")
def found():
    return {im.name: locate(im.image(), im.radius_px) for im in IMAGES}


def test_the_real_set_is_there():
    assert len(IMAGES) >= 3


@pytest.mark.parametrize("name", NAMES)
def test_real_image_recall_precision_and_accuracy_above_the_floor(name, found):
    im = IMAGES[NAMES.index(name)]
    s = score(found[name].uv, im)
    assert s["recall"] >= 0.98, s
    assert s["precision"] >= 0.98, s
    assert s["median_px"] <= 1.5, s


@pytest.mark.parametrize("name", NAMES)
def test_never_below_the_hough_baseline_recall(name, found):
    im = IMAGES[NAMES.index(name)]
    ours = score(found[name].uv, im)["recall"]
    theirs = score(hough(im.image(), im.radius_px), im)["recall"]
    assert ours >= theirs


@pytest.mark.parametrize("name", NAMES)
def test_packed_robots_are_split_count_per_cluster(name, found):
    im = IMAGES[NAMES.index(name)]
    R = im.radius_px
    # Clusters: labelled robots closer than 2.5 radii (edge gaps under half a radius) linked.
    pairs = cKDTree(im.xy).query_pairs(2.5 * R, output_type="ndarray")
    n = len(im.xy)
    from scipy.sparse import coo_matrix
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else \
        coo_matrix((n, n))
    k, lab = connected_components(adj, directed=False)
    sizes = np.bincount(lab, minlength=k)
    packed = [c for c in range(k) if sizes[c] >= 2 and im.sure[lab == c].all()]
    if not packed:
        pytest.skip(f"{name} has no packed cluster")
    uv = found[name].uv + 0.5
    d, j = cKDTree(im.xy).query(uv)
    near = d < R
    for c in packed:
        got = int(np.count_nonzero(near & (lab[j] == c)))
        assert got == sizes[c], f"cluster of {sizes[c]} robots near {im.xy[lab == c].mean(0).round()}: {got} found"


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_robot_radius_is_estimated_from_the_image_alone(name):
    im = IMAGES[NAMES.index(name)]
    est = estimate_radius([im.image()])
    # Within a quarter: the detector tolerates that much (the radius it fits
    # to each outline does the rest).
    assert abs(est.radius_px / im.radius_px - 1) < 0.25, est


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_a_plain_video_of_the_image_is_tracked_with_the_radius_it_estimates(name):
    # What `kbarena track` on footage without a config finds: drawn ink and
    # coloured marks (one image has numbers and rings drawn over the robots)
    # are not robots, every robot is.
    im = IMAGES[NAMES.index(name)]
    uv, radius = track(im.image())
    s = score(uv, im)
    assert s["recall"] >= 0.97 and s["precision"] >= 0.98, (s, radius)
    assert s["median_px"] <= 1.5, s


def test_a_changed_copy_carries_its_labels_along():
    # A dark disc at a labelled point (origin at the top-left pixel corner)
    # is still under the label once scaled or turned.
    img = np.full((60, 90, 3), 200, np.uint8)
    yy, xx = np.mgrid[0:60, 0:90] + 0.5
    img[(xx - 30.0) ** 2 + (yy - 20.0) ** 2 < 36] = 20
    im = RealImage("disc", None, np.array([[30.0, 20.0]]), np.array([6.0]), np.array([True]))
    for name in ("half_size", "double_size", "quarter_turn"):
        out, lab = variant(img, im, name)
        x, y = lab.xy[0]
        assert out[int(y), int(x)].max() < 100, name
        assert lab.r[0] == pytest.approx(6.0 * {"half_size": 0.5, "double_size": 2.0}.get(name, 1.0))


@pytest.mark.parametrize("kind", ["half_size", "defocus_2px", "noise_8", "quarter_turn"])
def test_the_detector_holds_on_copies_changed_as_other_cameras_differ(kind):
    # Floors a little below what `kbarena bench real --variants` reports.
    for im in IMAGES:
        img, lab = variant(im.image(), im, kind)
        s = score(locate(img, lab.radius_px).uv, lab)
        assert s["recall"] >= 0.9 and s["precision"] >= 0.98, (im.name, kind, s)


@pytest.mark.parametrize("name", NAMES)
def test_no_two_robots_are_found_closer_than_rigid_discs_allow(name, found):
    # Two Kilobots' centres are two radii apart at the least; a fit pulled
    # half off a robot (towards its LED glow or shadow) is not a second one.
    im = IMAGES[NAMES.index(name)]
    uv = found[name].uv
    if len(uv) > 1:
        d, _ = cKDTree(uv).query(uv, k=2)
        assert d[:, 1].min() >= 1.75 * im.radius_px, d[:, 1].min() / im.radius_px
