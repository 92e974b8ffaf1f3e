"""The camera of a loop: the one in the config, or anything that stands in for
it -- a plain video file, an image folder or numbered pattern, a recorded run
(``.mcap``), a device number -- wherever a camera goes (``kbarena run``,
``kbarena node camera``, ``kbarena replay``)."""
from __future__ import annotations

import os

from arena.errors import ConfigError


def open_camera(cfg, camera: str | None = None, *, fps: float | None = None):
    """A :class:`vision.sources.FrameSource`.

    Parameters
    ----------
    cfg : ArenaConfig
        ``[vision.source]`` is used when ``camera`` is None.
    camera : str, optional
        A video file, an image folder or pattern, a ``.mcap`` recording, or a
        camera device number.
    fps : float, optional
        Frame rate to assume for a video or images that carry none (frames/s).
    """
    from vision.sources import SourceError, open_source, source_from_config

    try:
        if camera is None:
            return source_from_config(cfg)
        if str(camera).endswith(".mcap"):
            from .runfile import McapFrameSource

            return McapFrameSource(camera)
        if str(camera).isdigit() and not os.path.exists(str(camera)):
            return open_source("camera", int(camera), fps=fps)
        return source_from_config(cfg, str(camera), fps=fps)
    except SourceError as e:
        raise ConfigError(str(camera) if camera else cfg.file, None if camera else "vision.source", str(e)) from None
