import numpy as np
import pytest

from arena.config import config_from_dict
from arena.geometry import points_in_polygon
from arena.shapes import outline_on_table, part_area, part_centroid, part_outline, part_pieces, part_radius


@pytest.mark.parametrize("shape", ["square", "rect", "L", "T", "C"])
def test_pieces_cover_outline_and_centre_of_mass(shape):
    part = config_from_dict({"parts": [{"shape": shape}]}).parts[0]
    pieces = part_pieces(part)
    outline = part_outline(part)
    rng = np.random.default_rng(0)
    lo, hi = outline.min(0), outline.max(0)
    pts = rng.uniform(lo, hi, size=(20000, 2))
    in_outline = points_in_polygon(pts, outline)
    in_pieces = np.any([points_in_polygon(pts, p) for p in pieces], axis=0)
    assert np.mean(in_outline != in_pieces) < 1e-3
    # Monte-Carlo centre of mass and area agree with the exact ones.
    assert np.allclose(pts[in_outline].mean(0), part_centroid(part), atol=2e-3)
    assert np.allclose((lo + hi) / 2, 0.0)
    assert np.isclose(in_outline.mean() * np.prod(hi - lo), part_area(part), rtol=0.03)
    assert part_radius(part) >= np.max(np.abs(outline))


def test_outline_on_table_rotates_about_centre():
    part = config_from_dict({"parts": [{"shape": "square"}]}).parts[0]
    o = outline_on_table(part, (1.0, 2.0, np.pi / 2))
    assert np.allclose(o.mean(0), [1.0, 2.0])
    assert np.allclose(np.sort(o[:, 0]), 1.0 + np.array([-0.075, -0.075, 0.075, 0.075]))
