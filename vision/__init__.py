"""The arena's sense: frames in, ArenaState (table metres) out.

    from vision import Pipeline, open_source
    pipe = Pipeline(cfg)
    with open_source("video", "run.mp4") as src:
        for frame in src:
            state = pipe.process(frame)
"""
from .config import VisionConfig, camera_model, vision_config
from .pipeline import Pipeline
from .sources import (CallableSource, CameraSource, Frame, FrameSource, ImageFolderSource, SourceError,
                      VideoFileSource, open_source, source_from_config)
from .tracking import Tracker

__all__ = ["Pipeline", "Tracker", "VisionConfig", "vision_config", "camera_model", "Frame", "FrameSource",
           "CameraSource", "VideoFileSource", "ImageFolderSource", "CallableSource", "SourceError", "open_source",
           "source_from_config"]
