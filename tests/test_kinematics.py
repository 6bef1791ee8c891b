"""JAX kinematics against MuJoCo C, Pinocchio and finite differences, at random configurations."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pinocchio as pin
import pytest
from arm_configs import random_configs

from bcijax.errors import InvalidParameter
from bcijax.ik import body_jacobian, forward, from_model, quaternion, site_jacobian, site_pose
from bcijax.robots import TOOL_SITE, load_model, model_path

N_CONFIGS = 1000


@functools.lru_cache
def batched_kinematics(name, dtype):
    """One compiled vmapped function per (robot, dtype), shared by the tests."""
    model = load_model(name)
    kin = from_model(model)
    site = kin.site_id(TOOL_SITE[name])

    @jax.jit
    def run(qs):
        """(B, nv) -> batch-first outputs; the tool site via vmap, all bodies via the batch-last path."""
        p, R, J = jax.jit(jax.vmap(lambda q: site_jacobian(kin, q, site)))(qs)
        frames = forward(kin, qs.T)
        return p, R, J, jnp.moveaxis(frames.x, -1, 0), jnp.moveaxis(frames.R, -1, 0)

    return model, run


def mujoco_reference(model, qs, site_name):
    data = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name)
    out = {"p": [], "R": [], "J": [], "x": [], "Rb": []}
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for q in qs:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        out["p"].append(data.site_xpos[site].copy())
        out["R"].append(data.site_xmat[site].reshape(3, 3).copy())
        out["J"].append(np.vstack([jacp, jacr]))
        out["x"].append(data.xpos.copy())
        out["Rb"].append(data.xmat.reshape(-1, 3, 3).copy())
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("name", ["jaco2", "wam"])
@pytest.mark.parametrize("dtype,tol", [(jnp.float64, 1e-9), (jnp.float32, 1e-5)])
def test_against_mujoco_c(name, dtype, tol):
    model, run = batched_kinematics(name, dtype)
    qs = random_configs(model, N_CONFIGS, seed=30)
    p, R, J, x, Rb = run(jnp.asarray(qs, dtype))
    assert p.dtype == dtype and J.dtype == dtype
    ref = mujoco_reference(model, qs, TOOL_SITE[name])
    np.testing.assert_allclose(p, ref["p"], atol=tol)
    np.testing.assert_allclose(R, ref["R"], atol=tol)
    np.testing.assert_allclose(J, ref["J"], atol=tol)
    np.testing.assert_allclose(x, ref["x"], atol=tol)
    np.testing.assert_allclose(Rb, ref["Rb"], atol=tol)


@pytest.mark.parametrize("name", ["jaco2", "wam"])
@pytest.mark.parametrize("dtype,tol", [(jnp.float64, 1e-9), (jnp.float32, 1e-5)])
def test_against_pinocchio(name, dtype, tol):
    model, run = batched_kinematics(name, dtype)
    qs = random_configs(model, N_CONFIGS, seed=31)
    p, R, J, _, _ = run(jnp.asarray(qs, dtype))
    pmodel = pin.buildModelFromMJCF(str(model_path(name)))
    pdata = pmodel.createData()
    frame = pmodel.getFrameId(TOOL_SITE[name])
    for i, q in enumerate(qs):
        pin.forwardKinematics(pmodel, pdata, q)
        pin.updateFramePlacements(pmodel, pdata)
        placement = pdata.oMf[frame]
        J_pin = pin.computeFrameJacobian(pmodel, pdata, q, frame, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(p[i], placement.translation, atol=tol)
        np.testing.assert_allclose(R[i], placement.rotation, atol=tol)
        np.testing.assert_allclose(J[i], J_pin, atol=tol)


@pytest.mark.parametrize("name", ["jaco2", "wam"])
def test_jacobian_against_finite_differences(name):
    model = load_model(name)
    kin = from_model(model)
    site = kin.site_id(TOOL_SITE[name])
    pose = jax.jit(lambda q: site_jacobian(kin, q, site))
    h = 1e-6
    for q in random_configs(model, 20, seed=32):
        _, R, J = pose(jnp.asarray(q))
        for j in range(model.nv):
            dq = np.zeros(model.nv)
            dq[j] = h
            p_plus, R_plus, _ = pose(jnp.asarray(q + dq))
            p_minus, R_minus, _ = pose(jnp.asarray(q - dq))
            np.testing.assert_allclose(J[:3, j], (p_plus - p_minus) / (2 * h), atol=1e-8)
            omega = (R_plus - R_minus) / (2 * h) @ np.asarray(R).T  # skew(omega)
            np.testing.assert_allclose(J[3:, j], [omega[2, 1], omega[0, 2], omega[1, 0]], atol=1e-8)


def test_base_frame_matches_mujoco():
    model = load_model("wam")
    kin = from_model(model)
    site, base = kin.site_id("pointer"), kin.body_id("link1")  # a moving "base" exercises the rotation
    data = mujoco.MjData(model)
    for q in random_configs(model, 10, seed=33):
        p, R, J = site_jacobian(kin, jnp.asarray(q), site)
        pb, Rb_site, Jb = site_jacobian(kin, jnp.asarray(q), site, base=base)
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        Rb, xb = data.xmat[base].reshape(3, 3), data.xpos[base]
        np.testing.assert_allclose(pb, Rb.T @ (np.asarray(p) - xb), atol=1e-12)
        np.testing.assert_allclose(Rb_site, Rb.T @ np.asarray(R), atol=1e-12)
        np.testing.assert_allclose(Jb[:3], Rb.T @ np.asarray(J[:3]), atol=1e-12)
        np.testing.assert_allclose(Jb[3:], Rb.T @ np.asarray(J[3:]), atol=1e-12)


def test_batch_last_equals_vmap_and_site_pose():
    model = load_model("jaco2")
    kin = from_model(model)
    site = kin.site_id("grasp")
    qs = jnp.asarray(random_configs(model, 16, seed=35))
    p, R, J = jax.jit(lambda q: site_jacobian(kin, q, site))(qs.T)
    pv, Rv, Jv = jax.jit(jax.vmap(lambda q: site_jacobian(kin, q, site)))(qs)
    np.testing.assert_allclose(jnp.moveaxis(p, -1, 0), pv, atol=1e-14)
    np.testing.assert_allclose(jnp.moveaxis(R, -1, 0), Rv, atol=1e-14)
    np.testing.assert_allclose(jnp.moveaxis(J, -1, 0), Jv, atol=1e-14)
    ps, Rs = site_pose(kin, qs[0], site)
    np.testing.assert_allclose(ps, pv[0], atol=1e-14)
    np.testing.assert_allclose(Rs, Rv[0], atol=1e-14)
    with pytest.raises(InvalidParameter, match="must have shape"):
        site_jacobian(kin, jnp.zeros(6), site)


@pytest.mark.parametrize("name,body", [("jaco2", "link5"), ("wam", "link7")])
def test_body_jacobian_against_mujoco(name, body):
    model = load_model(name)
    kin = from_model(model)
    b = kin.body_id(body)
    data = mujoco.MjData(model)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    run = jax.jit(jax.vmap(lambda q: body_jacobian(kin, q, b)))
    qs = random_configs(model, 50, seed=36)
    p, R, J = run(jnp.asarray(qs))
    for i, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_jacBody(model, data, jacp, jacr, b)
        np.testing.assert_allclose(p[i], data.xpos[b], atol=1e-12)
        np.testing.assert_allclose(R[i], data.xmat[b].reshape(3, 3), atol=1e-12)
        np.testing.assert_allclose(J[i], np.vstack([jacp, jacr]), atol=1e-12)


def test_unsupported_joints_and_names():
    free = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(InvalidParameter, match="hinge joints only"):
        from_model(free)
    with pytest.raises(InvalidParameter, match="site"):
        from_model(load_model("jaco2")).site_id("nope")


def test_quaternions_against_mujoco():
    rng = np.random.default_rng(34)
    for _ in range(100):
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        r = rng.standard_normal(4)
        r /= np.linalg.norm(r)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q)
        np.testing.assert_allclose(quaternion.to_matrix(jnp.asarray(q)), mat.reshape(3, 3), atol=1e-12)
        back = np.asarray(quaternion.from_matrix(jnp.asarray(mat.reshape(3, 3))))
        np.testing.assert_allclose(back, q * np.sign(q[0]), atol=1e-10)
        prod = np.zeros(4)
        mujoco.mju_mulQuat(prod, q, r)
        np.testing.assert_allclose(quaternion.multiply(jnp.asarray(q), jnp.asarray(r)), prod, atol=1e-12)
        v, inverse, turned = rng.standard_normal(3), np.zeros(4), np.zeros(3)
        mujoco.mju_negQuat(inverse, q)
        mujoco.mju_rotVecQuat(turned, v, q)
        for xp in (np, jnp):  # the plants call them on NumPy arrays, the graph on JAX arrays
            np.testing.assert_allclose(
                quaternion.multiply(xp.asarray(q), xp.asarray(r), xp), prod, atol=1e-12
            )
            np.testing.assert_allclose(quaternion.conjugate(xp.asarray(q), xp), inverse, atol=0)
            np.testing.assert_allclose(
                quaternion.rotate(xp.asarray(q), xp.asarray(v), xp), turned, atol=1e-12
            )
    np.testing.assert_allclose(
        quaternion.from_xyzw(jnp.asarray([-0.5, 0.5, 0.5, -0.5])), [-0.5, -0.5, 0.5, 0.5]
    )


def test_orientation_error():
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    R = quaternion.axis_angle_matrix(jnp.asarray(axis), 0.3)
    Rd = quaternion.axis_angle_matrix(jnp.asarray(axis), 1.1) @ R.T @ R  # rotation by 1.1 about axis
    e = quaternion.orientation_error(Rd, R)  # from R to Rd: 0.8 rad about axis
    np.testing.assert_allclose(e, np.sin(0.4) * axis, atol=1e-12)
    np.testing.assert_allclose(quaternion.orientation_error(R, R), 0.0, atol=1e-12)
