"""Self-collision of the shipped arm models (issue 14): MuJoCo C contacts over random configurations.

The models exclude, in their ``<contact>`` sections, the body pairs whose geoms overlap by construction
(``EXCLUDED``; the reasons are in the XML comments and docs/robots.md). Every other pair of arm geoms
keeps colliding. Within the joint ranges only the fold-over pairs of ``FOLD_PAIRS`` ever touch, at most on
the fraction of configurations given there (measured at 20,000 configurations, seed 1, and 200,000,
seed 99; the bound is about twice the larger). Links at kinematic distance <= 2 never touch, and the
named poses (candle, park, seed 001's initial configuration) are free of any contact of an arm geom.
The references are MuJoCo's contacts and a copy of each model with its exclusions deleted.
"""

import mujoco
import numpy as np
import pytest
from arm_configs import random_configs

from bcijax.papers.jaquier import INITIAL_Q_RAD
from bcijax.robots import load_model, model_path, park_pose

ARMS = {"wam": "wam_base", "jaco2": "jaco2_base"}

#: The body pairs each model excludes; True where the geoms overlap at every configuration.
EXCLUDED = {
    "wam": {
        ("wam_base", "link1"): True,  # the shoulder capsule inside the base cylinder, on the J1 axis
        ("wam_base", "link2"): True,  # link2's capsule along the J2 axis dips into the base's top
        ("link1", "link3"): True,  # the upper arm's root inside the shoulder capsule's round end
        ("link3", "link5"): True,  # upper arm and forearm at the elbow
        ("link5", "link7"): True,  # forearm and flange at the wrist
        ("wam_base", "link3"): False,  # the base cylinder's rim and the upper arm's root, |J2| > ~1.7
    },
    "jaco2": {("jaco2_base", "link1"): True},  # link1's capsule inside the base cylinder, on the J1 axis
}

#: Genuine fold-over pairs (geom names) and the largest fraction of random configurations in contact.
#: Measured (20,000 configurations seed 1 / 200,000 seed 99): in the comments.
FOLD_PAIRS = {
    "wam": {
        ("link3", "wrist"): 0.025,  # 1.17% / 1.27%: forearm folded onto the upper arm, J4 > 3.05
        ("flange", "link3"): 0.022,  # 1.03% / 1.05%
        ("link3", "pointer"): 0.012,  # 0.53% / 0.59%
        ("base", "pointer"): 0.005,  # 0.19% / 0.19%
        ("link1", "pointer"): 0.003,  # 0.07% / 0.07%
        ("base", "flange"): 0.002,  # 0.02% / 0.03%
        ("flange", "link1"): 0.001,  # 0 / 0.0025%
    },
    "jaco2": {
        ("hand", "link1"): 0.018,  # 0.80% / 0.84%
        ("hand", "link2"): 0.016,  # 0.74% / 0.73%
        ("base", "hand"): 0.015,  # 0.64% / 0.69%
        ("base", "link6"): 0.008,  # 0.34% / 0.33%
        ("base", "link5"): 0.005,  # 0.17% / 0.16%
        ("link1", "link6"): 0.003,  # 0.10% / 0.10%
        ("link2", "link6"): 0.002,  # 0.03% / 0.03%
        ("hand", "link3"): 0.002,  # 0.01% / 0.02%
        ("link1", "link5"): 0.002,  # 0.01% / 0.02%
    },
}

N_CONFIGS = 2000


def _name(model, kind, i):
    return mujoco.mj_id2name(model, kind, i)


def _body(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _geom(model, name):
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)


def _without_exclusions(name):
    """The model of ``name`` compiled from its file with every ``<exclude>`` deleted."""
    spec = mujoco.MjSpec.from_file(str(model_path(name)))
    for exclude in list(spec.excludes):
        spec.delete(exclude)
    model = spec.compile()
    assert model.nexclude == 0
    return model


def _arm_geoms(model, arm):
    root = _body(model, ARMS[arm])
    return {g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == root}


def _depth(model, body):
    depth = 0
    while body != 0:
        body, depth = model.body_parentid[body], depth + 1
    return depth


def _kinematic_distance(model, b1, b2):
    """Number of parent-child steps between two bodies of the tree (0: the same body, 1: parent and child)."""
    d1, d2 = _depth(model, b1), _depth(model, b2)
    steps = 0
    while b1 != b2:
        if d1 >= d2:
            b1, d1 = model.body_parentid[b1], d1 - 1
        else:
            b2, d2 = model.body_parentid[b2], d2 - 1
        steps += 1
    return steps


def _arm_contacts(model, data, arm):
    """Sorted (geom name, geom name) of every contact with an arm geom on either side."""
    arm_geoms = _arm_geoms(model, arm)
    out = []
    for c in data.contact[: data.ncon]:
        if c.geom1 in arm_geoms or c.geom2 in arm_geoms:
            g1, g2 = (_name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (c.geom1, c.geom2))
            out.append(tuple(sorted((g1, g2))))
    return out


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_the_exclusions_are_the_documented_ones_and_overlap(arm):
    """The model excludes exactly ``EXCLUDED``, and each of those body pairs overlaps (mj_geomDistance < 0):
    at every sampled configuration for the pairs marked True, on 5-30% of them for the WAM's base and
    upper arm."""
    model = load_model(arm)
    names = {
        tuple(sorted(_name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in (s >> 16, s & 0xFFFF)))
        for s in (int(x) for x in model.exclude_signature)
    }
    assert names == {tuple(sorted(p)) for p in EXCLUDED[arm]}

    bare = _without_exclusions(arm)
    data = mujoco.MjData(bare)
    qs = random_configs(bare, 300, seed=41)
    geoms_of = {b: [g for g in range(bare.ngeom) if bare.geom_bodyid[g] == b] for b in range(bare.nbody)}
    for (n1, n2), always in EXCLUDED[arm].items():
        b1, b2 = _body(bare, n1), _body(bare, n2)
        overlapping = []
        for q in qs:
            data.qpos[:] = q
            mujoco.mj_kinematics(bare, data)
            d = min(
                mujoco.mj_geomDistance(bare, data, g1, g2, 1.0, None)
                for g1 in geoms_of[b1]
                for g2 in geoms_of[b2]
            )
            overlapping.append(d < 0)
        fraction = np.mean(overlapping)
        assert (fraction == 1.0) if always else (0.05 < fraction < 0.3), (n1, n2, fraction)


def test_wam_exclusions_hide_nothing_else():
    """Two body exclusions of the WAM also cover geoms that do not overlap: the pointer (link7) against the
    forearm (link5) and the upper arm's distal part against the base stay clear within the ranges."""
    model = load_model("wam")
    data = mujoco.MjData(model)
    pointer, forearm, base, upper = (_geom(model, n) for n in ("pointer", "link5", "base", "link3"))
    fromto = np.zeros(6)
    worst_pointer, farthest_base_contact = np.inf, 0.0
    shoulder = np.array([0.0, 0.0, 0.346])
    for q in random_configs(model, 2000, seed=42):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        worst_pointer = min(worst_pointer, mujoco.mj_geomDistance(model, data, pointer, forearm, 1.0, None))
        if mujoco.mj_geomDistance(model, data, base, upper, 1.0, fromto) < 0:
            assert abs(q[1]) > 1.6
            farthest_base_contact = max(farthest_base_contact, np.linalg.norm(fromto[3:] - shoulder))
    assert worst_pointer > 0.02
    assert 0.1 < farthest_base_contact < 0.16  # always the upper arm's root, next to the J2 axis


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_random_configurations_touch_only_fold_over_pairs(arm):
    """Over random configurations within the ranges every arm-arm contact is a documented fold-over pair,
    within its bound, between links at kinematic distance > 2; without the exclusions the same sample
    has contacts at every configuration."""
    model = load_model(arm)
    bare = _without_exclusions(arm)
    data, bare_data = mujoco.MjData(model), mujoco.MjData(bare)
    seen = {}
    bare_clean = 0
    for q in random_configs(model, N_CONFIGS, seed=43):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        for c in data.contact[: data.ncon]:
            b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
            assert _kinematic_distance(model, b1, b2) > 2
        for pair in set(_arm_contacts(model, data, arm)):
            assert pair in FOLD_PAIRS[arm], (pair, q)
            seen[pair] = seen.get(pair, 0) + 1
        bare_data.qpos[:] = q
        mujoco.mj_forward(bare, bare_data)
        bare_clean += bare_data.ncon == 0
    assert bare_clean == 0
    for pair, count in seen.items():
        assert count / N_CONFIGS <= FOLD_PAIRS[arm][pair], (pair, count)
    # the fold-over contacts are still detected: the most frequent pairs appear in the sample
    frequent = {p for p, bound in FOLD_PAIRS[arm].items() if bound >= 0.01}
    assert frequent <= set(seen)


def test_kinematic_distance_helper():
    model = load_model("wam")
    b = {n: _body(model, n) for n in ("wam_base", "link1", "link2", "link3", "link7")}
    assert _kinematic_distance(model, b["wam_base"], b["link1"]) == 1
    assert _kinematic_distance(model, b["link1"], b["link3"]) == 2
    assert _kinematic_distance(model, b["link3"], b["wam_base"]) == 3
    assert _kinematic_distance(model, b["link7"], b["link7"]) == 0
    assert _kinematic_distance(model, b["link7"], b["wam_base"]) == 7


def _contact_row_pairs(model, data, arm):
    """(geom name, geom name) of every contact constraint row (any cone) with an arm geom on either side,
    read from efc_type / efc_id of the last constraint update."""
    contact = [
        int(mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS),
        int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL),
        int(mujoco.mjtConstraint.mjCNSTR_CONTACT_ELLIPTIC),
    ]
    arm_geoms = _arm_geoms(model, arm)
    out = []
    for row in np.flatnonzero(np.isin(data.efc_type[: data.nefc], contact)):
        c = data.contact[int(data.efc_id[row])]
        if c.geom1 in arm_geoms or c.geom2 in arm_geoms:
            g1, g2 = (_name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (c.geom1, c.geom2))
            out.append(tuple(sorted((g1, g2))))
    return out


#: Contacts of the scenes at a named pose that are the scene's design, not the arm's: wam_board.xml puts
#: the board where the pointer's tip is at seed 001's initial configuration (tip at x = 0.805 m, the
#: board's mid-plane; its face at 0.800 m), so the pointer's capsule sits 12.9 mm deep in the board, and
#: the IK excludes that pair (bcijax.sim.wam_reach). Every other arm geom clears the board there.
SCENE_CONTACTS = {("wam_board", "seed 001 initial"): {("board", "pointer")}}


def _named_poses():
    jaco2 = load_model("jaco2")
    candle = jaco2.key_qpos[mujoco.mj_name2id(jaco2, mujoco.mjtObj.mjOBJ_KEY, "candle")].copy()
    np.testing.assert_array_equal(candle, np.full(7, np.pi))
    np.testing.assert_array_equal(INITIAL_Q_RAD, [0, 0.69, 0, 1.57, 0, -0.69, 0])
    return [
        ("jaco2", "candle", candle),
        ("jaco2", "park", park_pose("jaco2")),
        ("wam", "park", park_pose("wam")),
        ("wam", "seed 001 initial", np.array(INITIAL_Q_RAD)),
    ]


@pytest.mark.parametrize("arm,pose,q", _named_poses(), ids=lambda x: x if isinstance(x, str) else "")
@pytest.mark.parametrize("scene", [False, True], ids=["bare", "scene"])
def test_named_poses_have_no_contact(arm, pose, q, scene):
    """No contact of an arm geom (with the arm, the table, the bottle, the floor or the board) at the named
    poses, after mj_forward and in the contact constraint rows of one mj_step from rest (apart from
    ``SCENE_CONTACTS``); the model without the exclusions does have such contacts there."""
    name = {"wam": "wam_board", "jaco2": "jaco2_table"}[arm] if scene else arm
    allowed = SCENE_CONTACTS.get((name, pose), set())
    for model, clean in ((load_model(name), True), (_without_exclusions(name), False)):
        data = mujoco.MjData(model)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        contacts = set(_arm_contacts(model, data, arm))
        assert (contacts <= allowed) == clean, (pose, contacts)
        assert allowed <= contacts
        mujoco.mj_step(model, data)
        rows = [p for p in _contact_row_pairs(model, data, arm) if p not in allowed]
        assert (rows == []) == clean, (pose, rows)
    if scene:  # the obstacles are there and clear: every moving arm geom's distance to them is positive
        names = [_name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
        arm_geoms = _arm_geoms(model, arm)
        obstacles = [g for g in range(model.ngeom) if g not in arm_geoms and model.geom_contype[g]]
        assert len(obstacles) == 2  # table and bottle, or floor and board
        mujoco.mj_kinematics(model, data)
        moving = [g for g in arm_geoms if model.body_weldid[model.geom_bodyid[g]] != 0]
        for g in moving:
            for o in obstacles:
                if tuple(sorted((names[g], names[o]))) not in allowed:
                    assert mujoco.mj_geomDistance(model, data, g, o, 1.0, None) > 0, (names[g], names[o])


def test_the_pointer_in_the_board_is_the_scene_design():
    """The one scene contact at a named pose: the pointer's tip on the board's mid-plane at seed 001's
    initial configuration, 12.9 mm of capsule (radius 8 mm) beyond the board's face; the flange clears it."""
    model = load_model("wam_board")
    data = mujoco.MjData(model)
    data.qpos[:] = INITIAL_Q_RAD
    mujoco.mj_forward(model, data)
    tip = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "pointer")]
    board = _geom(model, "board")
    assert tip[0] == pytest.approx(model.geom_pos[board, 0], abs=1e-3)
    (c,) = data.contact[: data.ncon]
    assert {_name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in (c.geom1, c.geom2)} == {
        "board",
        "pointer",
    }
    face = model.geom_pos[board, 0] - model.geom_size[board, 0]
    assert c.dist == pytest.approx(-(tip[0] - face + model.geom_size[_geom(model, "pointer"), 0]), abs=1e-9)
    assert mujoco.mj_geomDistance(model, data, _geom(model, "flange"), board, 1.0, None) > 0.05


@pytest.mark.parametrize("arm", ["wam", "jaco2"])
def test_one_step_from_rest_has_no_arm_contact_rows(arm):
    """One mj_step from rest at random configurations: contact constraint rows only from fold-over pairs
    (none at most configurations); the copy without exclusions has rows from the excluded pairs at each."""
    model, bare = load_model(arm), _without_exclusions(arm)
    clean_steps = 0
    for q in random_configs(model, 20, seed=44):
        rows = {}
        for m in (model, bare):
            data = mujoco.MjData(m)
            data.qpos[:] = q
            mujoco.mj_step(m, data)
            rows[m is model] = _contact_row_pairs(m, data, arm)
        assert set(rows[True]) <= set(FOLD_PAIRS[arm])
        assert len(rows[False]) > len(rows[True])
        clean_steps += rows[True] == []
    assert clean_steps >= 17


@pytest.mark.parametrize("name", ["wam", "jaco2", "wam_board", "jaco2_table"])
def test_kinematics_unchanged_by_the_contact_section(name):
    """Against a copy compiled without the exclusions: every compiled kinematic, inertial, joint, site,
    geom and actuator array is equal, and so is every body's and site's pose at random configurations."""
    model, bare = load_model(name), _without_exclusions(name)
    assert model.nexclude > 0
    fields = [
        "body_parentid", "body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass", "body_inertia",
        "jnt_type", "jnt_bodyid", "jnt_pos", "jnt_axis", "jnt_range", "jnt_limited", "jnt_actfrcrange",
        "dof_damping", "dof_armature", "site_bodyid", "site_pos", "site_quat", "geom_bodyid", "geom_type",
        "geom_size", "geom_pos", "geom_quat", "geom_contype", "geom_conaffinity", "actuator_trnid",
        "actuator_gainprm", "actuator_biasprm", "actuator_ctrlrange", "key_qpos",
    ]  # fmt: skip
    for field in fields:
        np.testing.assert_array_equal(getattr(model, field), getattr(bare, field), err_msg=field)
    data, bare_data = mujoco.MjData(model), mujoco.MjData(bare)
    for q in random_configs(model, 5, seed=45):
        for m, d in ((model, data), (bare, bare_data)):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
        for field in ("xpos", "xquat", "xipos", "site_xpos", "site_xmat", "geom_xpos", "geom_xmat"):
            np.testing.assert_array_equal(getattr(data, field), getattr(bare_data, field), err_msg=field)
