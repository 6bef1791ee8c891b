"""The IK's layout: no import cycle, no function-local imports, the rollout steps a Plant."""

import ast
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from bcijax.ik import kinematics, quaternion, srmtp
from bcijax.robots import arm_limits, load_model
from bcijax.sim.plant import KINEMATIC, Plant

IK = pathlib.Path(srmtp.__file__).parent


def test_no_function_local_imports_in_the_ik():
    """A function-local import is how a cycle hides (srmtp.step used to import fast.step that way)."""
    for path in IK.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                inner = [n for n in ast.walk(node) if isinstance(n, ast.Import | ast.ImportFrom)]
                assert not inner, f"{path.name}:{node.name} imports inside a function"


def test_fast_path_and_shared_logic_import_without_the_reference_solver():
    code = "import sys, bcijax.ik.fast, bcijax.ik.priority; print('bcijax.ik.srmtp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"  # fast -> priority only: no cycle through srmtp


def test_dead_code_is_gone():
    assert not hasattr(quaternion, "to_xyzw")  # (conjugate is back: the physics plants' grasp uses it)
    assert not hasattr(srmtp.IKModel, "n_set")


def test_rollout_steps_the_given_plant():
    """A plant that tracks only half the commanded velocity, against a hand-written loop of step."""
    mj = load_model("jaco2_table")
    limits = arm_limits(mj)
    lo = np.where(limits.limited, limits.lower_rad, 0.0)
    hi = np.where(limits.limited, limits.upper_rad, 2 * np.pi)
    m = srmtp.ik_model(mj, "grasp")
    params = srmtp.ik_params(dtype=jnp.float64)
    q0 = jnp.asarray(np.random.default_rng(90).uniform(lo + 0.4, hi - 0.4))
    p, R = kinematics.site_pose(m.kin, q0, m.tool_site)
    p_t = p + jnp.array([0.05, -0.04, 0.03])
    half = Plant(
        init=lambda q: (q, jnp.zeros(())),
        step=lambda s, qdot, dt: (s[0] + 0.5 * qdot * dt, s[1] + dt),
        position=lambda s: s[0],
    )
    run = jax.jit(lambda q: srmtp.rollout(m, params, q, p_t, R, 5, half))
    q_end, log = run(q0)
    step = jax.jit(lambda q: srmtp.step(m, params, q, p_t, R).qdot)
    q = q0
    for t in range(5):
        np.testing.assert_allclose(log.q[t], q, atol=1e-12)
        q = q + 0.5 * step(q) * params.dt_s
    np.testing.assert_allclose(q_end, q, atol=1e-12)
    q_kin, _ = jax.jit(lambda q: srmtp.rollout(m, params, q, p_t, R, 5, KINEMATIC))(q0)
    assert np.abs(np.asarray(q_kin - q0)).max() > 1.5 * np.abs(np.asarray(q_end - q0)).max()
