import numpy as np

from vision.config import TrackConfig
from vision.tracking import Tracker, assign

FPS = 15.0


def _run(tracker, frames, noise=0.0005, seed=0):
    rng = np.random.default_rng(seed)
    outs = []
    for k, xy in enumerate(frames):
        z = xy + rng.normal(0, noise, xy.shape)
        outs.append(tracker.update(k / FPS, z))
    return outs


def _ids_by_truth(outs, frames):
    """For each frame, the track id nearest each truth robot."""
    res = []
    for o, xy in zip(outs, frames):
        d = np.linalg.norm(o.xy[None] - xy[:, None], axis=2)
        res.append(o.ids[np.argmin(d, axis=1)])
    return np.array(res)


def test_two_robots_crossing_keep_their_identities():
    # Two Kilobots drive through each other's path at 1 cm/s and touch
    # (centres 33 mm apart at closest) while passing.
    t = np.arange(90) / FPS
    a = np.c_[-0.05 + 0.01 * t, np.full_like(t, 0.0)]
    b = np.c_[0.05 - 0.01 * t, np.full_like(t, 0.033)]
    frames = [np.stack([a[k], b[k]]) for k in range(len(t))]
    outs = _run(Tracker(), frames)
    ids = _ids_by_truth(outs, frames)
    assert len(set(ids[:, 0])) == 1 and len(set(ids[:, 1])) == 1
    assert ids[0, 0] != ids[0, 1]
    assert np.abs(outs[-1].xy - frames[-1]).max() < 0.002
    # Heading from motion: a moves along +x, b along -x.
    last = outs[-1]
    ia = np.argmin(np.linalg.norm(last.xy - frames[-1][0], axis=1))
    assert abs(last.heading[ia]) < 0.3
    assert abs(abs(last.heading[1 - ia]) - np.pi) < 0.3


def test_a_cluster_forming_keeps_every_identity():
    rng = np.random.default_rng(3)
    n = 40
    start = rng.uniform(-0.3, 0.3, (n, 2))
    # Hexagonal target spots around the light, assigned to the nearest robots.
    ring = []
    pitch = 0.034
    for i in range(-4, 5):
        for j in range(-4, 5):
            ring.append([(i + 0.5 * (j % 2)) * pitch, j * pitch * np.sqrt(3) / 2])
    ring = np.array(ring)
    ring = ring[np.argsort(np.linalg.norm(ring, axis=1))][:n]
    from scipy.optimize import linear_sum_assignment
    cost = np.linalg.norm(start[:, None] - ring[None], axis=2)
    r, c = linear_sum_assignment(cost)
    goal = ring[c[np.argsort(r)]]
    frames = []
    xy = start.copy()
    for _ in range(int(45 * FPS)):
        d = goal - xy
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        xy = xy + d * np.minimum(1.0, 0.01 / FPS / np.maximum(dist, 1e-9))
        frames.append(xy.copy())
    outs = _run(Tracker(), frames)
    ids = _ids_by_truth(outs, frames)
    assert (ids == ids[0]).all()
    assert len(set(ids[0])) == n
    assert len(outs[-1].ids) == n


def test_robot_picked_up_then_put_down_elsewhere():
    cfg = TrackConfig(max_coast=3, lost_timeout=1.0)
    tr = Tracker(cfg)
    base = np.array([[0.0, 0.0], [0.2, 0.0]])
    for k in range(10):
        out = tr.update(k / FPS, base)
    keep_id = out.ids[np.argmin(np.linalg.norm(out.xy - base[0], axis=1))]
    # Robot 1 lifted away: coasts a few frames, then is no longer reported.
    for k in range(10, 20):
        out = tr.update(k / FPS, base[:1])
    assert list(out.ids) == [keep_id]
    # Put down 30 cm away: a new identity (no fiducial can say otherwise),
    # confirmed after two sightings.
    far = np.array([[0.0, 0.0], [0.2, 0.3]])
    out = tr.update(20 / FPS, far)
    assert len(out.ids) == 1
    out = tr.update(21 / FPS, far)
    assert len(out.ids) == 2 and keep_id in out.ids
    assert max(out.ids) > 1


def test_lost_track_recovers_its_identity_nearby():
    tr = Tracker(TrackConfig(max_coast=2, lost_timeout=5.0))
    p = np.array([[0.1, 0.1]])
    for k in range(5):
        out = tr.update(k / FPS, p)
    rid = out.ids[0]
    for k in range(5, 15):          # hidden (a hand, glare) for 10 frames
        out = tr.update(k / FPS, np.zeros((0, 2)))
    assert len(out.ids) == 0
    out = tr.update(15 / FPS, p + 0.01)
    assert list(out.ids) == [rid]
    assert tr.recoveries == 1


def test_robots_entering_and_leaving():
    tr = Tracker(TrackConfig(max_coast=2, lost_timeout=0.5))
    out = tr.update(0.0, np.array([[0.0, 0.0]]))
    assert len(out.ids) == 1            # the first frame is taken as it is
    out = tr.update(1 / FPS, np.array([[0.0, 0.0], [0.5, 0.4]]))
    assert len(out.ids) == 1            # a newcomer is tentative for one frame
    out = tr.update(2 / FPS, np.array([[0.0, 0.0], [0.5, 0.4]]))
    assert len(out.ids) == 2
    for k in range(3, 30):
        out = tr.update(k / FPS, np.array([[0.5, 0.4]]))
    assert len(out.ids) == 1 and tr.n_tracks == 1


def test_a_single_false_detection_never_becomes_a_track():
    tr = Tracker()
    p = np.array([[0.0, 0.0]])
    tr.update(0.0, p)
    out = tr.update(1 / FPS, np.array([[0.0, 0.0], [0.3, 0.3]]))
    for k in range(2, 6):
        out = tr.update(k / FPS, p)
    assert len(out.ids) == 1 and tr.n_tracks == 1


def test_assign_matches_hungarian_on_ambiguous_pairs():
    rows = np.array([0, 0, 1, 1, 2])
    cols = np.array([0, 1, 0, 1, 2])
    cost = np.array([1.0, 2.0, 1.5, 10.0, 0.1])
    r, c = assign(rows, cols, cost, 3, 3)
    got = dict(zip(r.tolist(), c.tolist()))
    assert got == {0: 1, 1: 0, 2: 2}
