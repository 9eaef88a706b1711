"""Honest contact: the hand's pad friction as robot.xml states it, the pair rule, the override, friction <= 1.0 for
every contact pair, and compliant contacts that deform under a finger load while rigid ones do not."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from stairgrasp.adapters.stair2.scene import SceneError, scene_from_dict
from stairgrasp.adapters.stair2.world import ROBOT_XML, SimWorld, WorldConfig, WorldError, pair_friction
from stairgrasp.clients.catalogue import (CLUTTER_ENVIRONMENTS, FOAM_CONTACT, SINGLE_CLASSES, class_named,
                                          scene_document)


def _pad_friction_in_mjcf() -> float:
    root = ET.parse(ROBOT_XML).getroot()
    pad = [d for d in root.iter("default") if d.get("class") == "bh_pad"]
    assert len(pad) == 1, "robot.xml states the pad friction in one default class 'bh_pad'"
    return float(pad[0].find("geom").get("friction").split()[0])


def _effective_friction(m: mujoco.MjModel, g1: int, g2: int) -> float:
    """The sliding friction MuJoCo gives a contact of geoms g1 and g2: an explicit pair's own value, else the
    geom with the higher priority's, else the larger of the two (MuJoCo's dynamic-contact rule)."""
    for p in range(m.npair):
        if {int(m.pair_geom1[p]), int(m.pair_geom2[p])} == {g1, g2}:
            return float(m.pair_friction[p, 0])
    if m.geom_priority[g1] != m.geom_priority[g2]:
        g = g1 if m.geom_priority[g1] > m.geom_priority[g2] else g2
        return float(m.geom_friction[g, 0])
    return float(max(m.geom_friction[g1, 0], m.geom_friction[g2, 0]))


def _collides(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    return bool(m.geom_contype[g1] & m.geom_conaffinity[g2] or m.geom_contype[g2] & m.geom_conaffinity[g1])


@pytest.fixture(scope="module")
def kitchen_world() -> SimWorld:
    """Six kitchen objects plus a foam block and a helmet shell: every kind of geom the catalogue builds."""
    rng = np.random.default_rng(3)
    pool = CLUTTER_ENVIRONMENTS["kitchen"]
    objs = [{"name": f"o{k}", **pool[k % len(pool)].build(rng)} for k in range(4)]
    objs.append({"name": "foam", **class_named(SINGLE_CLASSES, "foam").build(rng)})
    objs.append({"name": "coil", **class_named(SINGLE_CLASSES, "coil of wire").build(rng)})
    doc = scene_document("contact_kitchen", objs, region=((0.35, 1.05), (-0.5, 0.5)), gap=0.01)
    with SimWorld(scene_from_dict(doc), seed=1) as w:
        yield w


def test_the_pad_friction_is_stated_in_robot_xml_and_below_one() -> None:
    pad = _pad_friction_in_mjcf()
    assert 0.0 < pad < 1.0  # not MuJoCo's default 1.0
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    hand = [g for g in range(m.ngeom) if m.geom_contype[g] == 2]
    assert len(hand) == 10 and all(m.geom_friction[g, 0] == pytest.approx(pad) for g in hand)


def test_every_contact_pair_has_friction_at_most_one(kitchen_world: SimWorld) -> None:
    w, m = kitchen_world, kitchen_world.model
    objects = np.nonzero(w.object_geoms)[0]
    others = [g for g in range(m.ngeom) if not w.object_geoms[g]]
    checked = 0
    for go in objects:
        for g in [*others, *objects]:
            if g != go and _collides(m, int(go), int(g)) or any(
                    {int(m.pair_geom1[p]), int(m.pair_geom2[p])} == {int(go), int(g)} for p in range(m.npair)):
                assert _effective_friction(m, int(go), int(g)) <= 1.0
                checked += 1
    assert checked > 1000
    # a hand x object pair follows the stated rule: the geometric mean of pad and object
    pad = _pad_friction_in_mjcf()
    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "palm_geom")
    for go in objects:
        mu = w.scene.objects[w.object_of_geom[go]].friction
        assert _effective_friction(m, palm, int(go)) == pytest.approx(math.sqrt(pad * mu), abs=1e-9)
    mujoco.mj_forward(m, w.data)
    assert all(w.data.contact[i].friction[0] <= 1.0 for i in range(w.data.ncon))


def _ball_in_the_palm(config: WorldConfig = WorldConfig(), pad: float | None = None) -> tuple[SimWorld, list[float]]:
    """A ball pushed 3 mm into the palm: the sliding friction of every hand-ball contact MuJoCo makes."""
    doc = scene_document("palm_ball", [{"name": "ball", "shape": {"type": "sphere", "radius": 0.04},
                                        "density": 500, "friction": 0.6}])
    if pad is not None:
        doc["pad_friction"] = pad
    w = SimWorld(scene_from_dict(doc), seed=0, config=config)
    m, d = w.model, w.data
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "palm")
    z_palm = d.site_xmat[sid].reshape(3, 3)[:, 2]
    a = w._obj_qadr[0]
    d.qpos[a:a + 3] = d.site_xpos[sid] + z_palm * (0.04 - 0.003) - np.array([0.0, 0.0, 0.04])
    mujoco.mj_forward(m, d)
    mu = [float(d.contact[i].friction[0]) for i in range(d.ncon)
          if w.hand_geoms[d.contact[i].geom1] or w.hand_geoms[d.contact[i].geom2]]
    return w, mu


def test_a_hand_contact_uses_the_pair_rule_and_the_pad_override_changes_it() -> None:
    pad = _pad_friction_in_mjcf()
    w, mu = _ball_in_the_palm()
    with w:
        assert mu and all(f == pytest.approx(pair_friction(pad, 0.6)) for f in mu)
        assert len(mu) == len({(w.data.contact[i].geom1, w.data.contact[i].geom2) for i in range(w.data.ncon)
                               if w.hand_geoms[w.data.contact[i].geom1] or w.hand_geoms[w.data.contact[i].geom2]})
    w, mu = _ball_in_the_palm(WorldConfig(pad_friction=0.5))
    with w:
        assert mu and all(f == pytest.approx(math.sqrt(0.5 * 0.6)) for f in mu)
        assert np.all(w.model.geom_friction[w.hand_geoms, 0] == 0.5)
    w, mu = _ball_in_the_palm(pad=0.3)  # the scene's option
    with w:
        assert mu and all(f == pytest.approx(math.sqrt(0.3 * 0.6)) for f in mu)


def test_pad_friction_above_one_is_refused() -> None:
    with pytest.raises(WorldError, match="pad_friction"):
        WorldConfig(pad_friction=1.2)
    doc = scene_document("x", [{"shape": {"type": "sphere", "radius": 0.04}, "density": 500}])
    doc["pad_friction"] = 1.5
    with pytest.raises(SceneError, match="pad_friction"):
        scene_from_dict(doc)


def _press(world: SimWorld, force: float) -> float:
    """Penetration [m] of a finger-link capsule (robot.xml's outer link: radius 10.5 mm, 80 g) pressed with
    ``force`` [N] onto the world's first object, with the contact parameters of the world's own hand pair
    (the palm's pair with the object's first geom), the object resting on a rigid floor."""
    m = world.model
    go = int(np.nonzero(world.object_geoms)[0][0])
    palm = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "palm_geom")
    p = next(p for p in range(m.npair) if {int(m.pair_geom1[p]), int(m.pair_geom2[p])} == {palm, go})
    solref = " ".join(f"{v:g}" for v in m.pair_solref[p])
    solimp = " ".join(f"{v:g}" for v in m.pair_solimp[p])
    friction = " ".join(f"{v:g}" for v in m.pair_friction[p])
    hx, hy, hz = m.geom_size[go]
    xml = f"""<mujoco><option timestep="0.002" cone="elliptic" impratio="10" integrator="implicitfast"/>
      <worldbody><geom name="floor" type="plane" size="1 1 0.1"/>
        <body pos="0 0 {hz}"><freejoint/><geom name="obj" type="box" size="{hx} {hy} {hz}" mass="0.3"/></body>
        <body name="finger" pos="0 0 {2 * hz + 0.0105}"><joint type="slide" axis="0 0 1"/>
          <geom name="finger" type="capsule" size="0.0105 0.0145" quat="0.7071068 0 0.7071068 0" mass="0.08"/>
        </body></worldbody>
      <contact><pair geom1="finger" geom2="obj" condim="4" friction="{friction}" solref="{solref}"
                     solimp="{solimp}"/></contact></mujoco>"""
    mm = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(mm)
    finger = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_BODY, "finger")
    fg = mujoco.mj_name2id(mm, mujoco.mjtObj.mjOBJ_GEOM, "finger")
    for i in range(1500):  # ramp the load over 1 s, hold 2 s
        d.xfrc_applied[finger, 2] = -force * min(1.0, i / 500)
        mujoco.mj_step(mm, d)
    return max([-d.contact[i].dist for i in range(d.ncon) if fg in (d.contact[i].geom1, d.contact[i].geom2)],
               default=0.0)


def _box_world(contact: dict | None) -> SimWorld:
    entry = {"name": "block", "shape": {"type": "box", "size": [0.36, 0.22, 0.08]}, "density": 30, "friction": 0.9}
    if contact is not None:
        entry["contact"] = contact
    return SimWorld(scene_from_dict(scene_document("press", [entry])), seed=0)


def test_a_compliant_foam_object_deforms_under_a_finger_load_and_a_rigid_one_does_not() -> None:
    with _box_world(FOAM_CONTACT) as foam:
        soft = [_press(foam, f) for f in (2.0, 5.0, 10.0)]
    with _box_world(None) as rigid:
        hard = [_press(rigid, f) for f in (2.0, 5.0, 10.0)]
    assert soft[0] < soft[1] < soft[2]  # penetration grows with force
    assert soft[2] > 0.008  # about a centimetre at 10 N (docs/simulation.md)
    assert soft[2] > 1.7 * soft[1] - 0.002  # roughly linear: a spring, not a step
    assert max(hard) < 0.0015  # a rigid contact stays within MuJoCo's usual millimetre
