"""The arena's sense: frames in, ArenaState (table metres) out.

    from vision import Pipeline, open_source
    pipe = Pipeline(cfg)
    pipe.learn_background(reference_frames)   # optional: the table with the lamp off
    with open_source("video", "run.mp4") as src:
        for frame in src:
            state = pipe.process(frame)

Without ``learn_background`` the board is learned from the first frame
(a lamp that is on then counts as board until it moves).
"""
from .background import BackgroundModel
from .config import VisionConfig, camera_model, vision_config
from .pipeline import Pipeline
from .sources import (CallableSource, CameraSource, Frame, FrameSource, ImageFolderSource, SourceError,
                      VideoFileSource, open_source, source_from_config)
from .tracking import Tracker

__all__ = ["Pipeline", "BackgroundModel", "Tracker", "VisionConfig", "vision_config", "camera_model", "Frame", "FrameSource",
           "CameraSource", "VideoFileSource", "ImageFolderSource", "CallableSource", "SourceError", "open_source",
           "source_from_config"]
