"""strokelab app layer: pipeline, CLI, batch and report over the four stages
(mocap → segment → patterns → playback)."""
__version__ = "0.1.0"
