"""Grasp selection: local point-cloud features, the logistic model, and the rankings it serves -- by P(good)
or the random baseline (seeds 000 ch. 5, 001). Candidates come from search (``robot_model.candidate``); the
hand numbers from ``robot_model.hand_geometry``. Pure numpy cores; no Zenoh, pydantic or Rerun."""

from .errors import SelectionError
from .features import (CONTACT_NORMAL_NAMES, FEATURE_NAMES, CloudIndex, FeatureConfig, compute_features,
                       feature_names)
from .model import (MODEL_FORMAT, MODEL_VERSION, CrossValidation, SelectionModel, TrainConfig, cross_validate,
                    load_model, save_model, score, train)
from .ranking import RANKERS, RankerName, random_choice, random_ranking, ranking_by_score

__all__ = [
    "CONTACT_NORMAL_NAMES",
    "FEATURE_NAMES",
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "RANKERS",
    "CloudIndex",
    "CrossValidation",
    "FeatureConfig",
    "RankerName",
    "SelectionError",
    "SelectionModel",
    "TrainConfig",
    "compute_features",
    "cross_validate",
    "feature_names",
    "load_model",
    "random_choice",
    "random_ranking",
    "ranking_by_score",
    "save_model",
    "score",
    "train",
]
