import pytest

from arena.config import config_from_dict
from calibration.config import calibration_config
from calibration.twin import make_twin, twin_truth

W, H = 480, 360


@pytest.fixture(scope="session")
def arena_cfg():
    return config_from_dict({"calibration": {"board": {"cols": 8, "rows": 5, "square": 0.03},
                                             "lamp": {"pan": [150.0, 200.0, 250.0, 300.0, 350.0, 400.0],
                                                      "tilt": [139.0, 144.0, 149.0]}}})


@pytest.fixture(scope="session")
def ccfg(arena_cfg):
    return calibration_config(arena_cfg)


@pytest.fixture(scope="session")
def truth(arena_cfg, ccfg):
    return twin_truth(arena_cfg, ccfg, width=W, height=H, seed=3)


@pytest.fixture()
def twin(arena_cfg, truth):
    return make_twin(truth, arena_cfg, seed=5)


@pytest.fixture(scope="session")
def board_views(arena_cfg, ccfg, truth):
    from calibration.targets import Board

    tw = make_twin(truth, arena_cfg, seed=7)
    tex, origin, texel = Board(ccfg.board).texture(square_px=16)
    imgs, _ = tw.board_views(tex, origin, texel, 12)
    return imgs


@pytest.fixture(scope="session")
def table_pts():
    from calibration.metrics import table_grid

    return table_grid(1.2, 0.9, n=15)

