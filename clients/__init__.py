"""stairgrasp clients: what drives the server (layer 4 of 4: protocol <- services <- adapters <- clients).

``GraspClient`` and the ``stairgrasp`` CLI; ``wiring.py``, the one module that puts services and adapters
together (``serve``, ``demo``, ``bench`` and ``train`` start services through it); the benchmarks
(``bench/``) and the offline training (``training/``), which drive simulated worlds through the adapter's API.
"""

from .client import GraspClient, GraspError

__all__ = ["GraspClient", "GraspError"]
