"""stairgrasp services: what serves a grasp request, robot-agnostic (layer 2 of 4: protocol <- services).

One subpackage per service (``perception``, ``search``, ``selection``, ``planning``, ``coordinator``), each a
pure core (numpy in, numpy out, frozen configs; no Zenoh, pydantic or Rerun) plus a thin ``service.py`` with
``build(ctx, config)``; services meet only on the wire. Shared parts: ``runtime/`` (sessions, queryables,
liveliness, worker pools, callers, ``BuildContext``, config files), ``robot_model/`` (the contracts adapters
implement — hand model, robot entry, the grasp candidate — and pinocchio/coal kinematics, IK, collision),
``robots.py`` (robot descriptions over the wire, models cached by hash), ``convert.py`` and ``targets.py``
(the wire edge), ``recorder.py`` (Rerun), ``validation.py``. Nothing here imports ``adapters`` or ``clients``.
"""
