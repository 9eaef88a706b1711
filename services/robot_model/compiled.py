"""The package's compiled kernels (numba, ``cache=True``) and their warm-up.

Kernels: ``aperture._extent_pass`` (the opening rule's extent), ``grid_verdicts.shape_verdicts`` and
``cube_tests.cube_verdicts`` (scene checks), ``self_pairs.pairs_meet`` (self-collision screen),
``chain_fk.chain_placements`` (batched FK). Each is compiled on first use and cached on disk; a process's first
use of any numba code also initialises numba itself (about a second on this 2-core host), so a service calls
``warm_up`` when it is built, not on its first request (nothing happens at import).
"""

from __future__ import annotations

import time

__all__ = ["warm_up"]


def warm_up() -> float:
    """Initialise numba and load one kernel from its cache (compiling it on a first run); returns the time it
    took [ms]. The other kernels load from their caches on first use (tens of ms each)."""
    from stairgrasp.services.robot_model.cube_tests import _point_cube

    t = time.perf_counter()
    _point_cube(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5)
    return (time.perf_counter() - t) * 1e3
