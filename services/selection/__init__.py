"""Grasp selection: local point-cloud features, the logistic model or the tree ensemble, and the rankings it serves -- by P(good)
or the random baseline (seeds 000 ch. 5, 001). Candidates come from search (``robot_model.candidate``); the
hand numbers from ``robot_model.hand_geometry``. Pure numpy cores; no Zenoh, pydantic or Rerun."""

from .errors import SelectionError
from .calibration import Reliability, brier_score, reliability
from .features import (CONTACT_NORMAL_NAMES, FEATURE_NAMES, FEATURE_SETS, GRASP_FEATURE_NAMES, OBJECT_FEATURE_NAMES,
                       CloudIndex, FeatureConfig, compute_features, feature_names, feature_set_config)
from .model import (MODEL_FORMAT, MODEL_VERSION, CrossValidation, SelectionModel, TrainConfig, cross_validate,
                    feature_names_of, load_model, save_model, score, train)
from .ranking import RANKERS, RankerName, random_ranking, ranking_by_score
from .trees import TREES_FORMAT, TreeModel, average_models, from_sklearn, score_trees

__all__ = [
    "CONTACT_NORMAL_NAMES",
    "FEATURE_NAMES",
    "FEATURE_SETS",
    "GRASP_FEATURE_NAMES",
    "MODEL_FORMAT",
    "MODEL_VERSION",
    "OBJECT_FEATURE_NAMES",
    "RANKERS",
    "CloudIndex",
    "CrossValidation",
    "FeatureConfig",
    "RankerName",
    "Reliability",
    "SelectionError",
    "SelectionModel",
    "TREES_FORMAT",
    "average_models",
    "TrainConfig",
    "TreeModel",
    "brier_score",
    "compute_features",
    "cross_validate",
    "feature_names",
    "feature_names_of",
    "feature_set_config",
    "from_sklearn",
    "load_model",
    "random_ranking",
    "reliability",
    "ranking_by_score",
    "save_model",
    "score",
    "score_trees",
    "train",
]
