"""The shared contract of kilobot-arena: messages, frames, calibration models, config."""
