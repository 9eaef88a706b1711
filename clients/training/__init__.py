"""Offline training of the two shipped models (``stairgrasp train perception|selection``, docs/training.md).

- ``perception``: the grasp-point classifier from synthetic scenes labelled by a geometric proxy (scikit-learn);
  the model's format, loading and scoring are the perception service's (``services/perception/classifier.py``);
- ``selection``: the candidate-selection model, cross-validated, with its held-out set;
- ``selection_data``: the selection training data, labelled by simulated grasp trials on the objects of the
  catalogue (``clients/catalogue.py``) through the simulation loop (``clients/simloop.py``).

Nothing is imported here: each module imports its own (scikit-learn, MuJoCo) when it is used.
"""

__all__: list[str] = []
