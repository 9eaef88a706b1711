"""The coordinator: the whole path of a grasp request over the other services."""

from .pipeline import Pipeline, PipelineConfig, RequestState
from .service import CONFIG, Coordinator, build

__all__ = ["Pipeline", "PipelineConfig", "RequestState", "CONFIG", "Coordinator", "build"]
