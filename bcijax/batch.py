"""The one place where batching, chunking and device transfer happen.

Library functions are written for one trial; :func:`map_chunked` vmaps such a function over the leading
axis of its batched arguments (shared arguments are broadcast) and runs it in fixed-size chunks, so
memory stays bounded and every chunk reuses one compiled executable (the last chunk is padded, never a
new shape). :func:`map_pooled` runs episodes of varying length (init, step until done, finish) on a
pool of vmapped lanes that take the next element as soon as theirs is done.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec
from tqdm.auto import tqdm

from bcijax.errors import InvalidParameter


@functools.lru_cache(maxsize=64)
def batched(fn: Callable[..., Any], n_shared: int, n_batched: int) -> Callable[..., Any]:
    """``jit(vmap(fn))`` over ``fn(*shared, *batched)``, cached so repeated calls share one compilation."""
    return jax.jit(jax.vmap(fn, in_axes=(None,) * n_shared + (0,) * n_batched))


def _batch_length(batch: Any) -> int:
    """The common, non-zero leading axis of every leaf of ``batch``."""
    leaves = jax.tree.leaves(batch)
    if not leaves:
        raise InvalidParameter("batch", batch, "must contain at least one array with a leading batch axis")
    n = int(np.shape(leaves[0])[0]) if np.ndim(leaves[0]) else 0
    for leaf in leaves:
        if np.ndim(leaf) == 0 or np.shape(leaf)[0] != n:
            raise InvalidParameter(
                "batch", np.shape(leaf), f"every leaf needs the same leading batch axis ({n})"
            )
    if n == 0:
        raise InvalidParameter("batch", n, "the batch must not be empty")
    return n


def _check_count(name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidParameter(name, value, "must be a positive integer")


def map_chunked(
    fn: Callable[..., Any],
    *batch: Any,
    shared: Sequence[Any] = (),
    chunk_size: int = 1024,
    progress: str | None = None,
) -> Any:
    """``fn(*shared, *element)`` for every element along axis 0 of the ``batch`` pytrees, as NumPy.

    ``shared`` arguments (e.g. parameters common to all trials) are traced, not baked in, so new values
    reuse the compiled function. The batch runs in chunks of ``chunk_size``, the last one padded by
    repeating its final element. ``progress`` names a progress bar on stderr (``None``: no bar; the
    environment variable ``BCIJAX_PROGRESS=0`` turns every bar off).
    """
    n = _batch_length(batch)
    _check_count("chunk_size", chunk_size)
    size = min(chunk_size, n)
    run = batched(fn, len(shared), len(batch))
    pieces = []
    quiet = progress is None or os.environ.get("BCIJAX_PROGRESS") == "0"
    bar = tqdm(range(0, n, size), desc=progress, unit="chunk", disable=quiet, leave=False)
    for start in bar:
        stop = min(start + size, n)
        index = np.minimum(np.arange(start, start + size), stop - 1)
        chunk = jax.tree.map(lambda a, index=index: jnp.asarray(a)[index], batch)
        out = run(*shared, *chunk)
        pieces.append(jax.tree.map(lambda a, count=stop - start: np.asarray(a)[:count], out))
    return jax.tree.map(lambda *parts: np.concatenate(parts, axis=0), *pieces)


@functools.lru_cache(maxsize=64)
def pooled(
    init: Callable[..., Any],
    step: Callable[..., Any],
    finish: Callable[..., Any],
    n_shared: int,
    n_batched: int,
    lanes: int,
    max_steps: int,
    refill_every: int,
    n_devices: int = 1,
    lanes_last: bool = False,
) -> Callable[..., Any]:
    """The jitted pool of :func:`map_pooled`: ``run(n_valid, *shared, *batch)``, cached per functions.

    With ``n_devices`` > 1 the batch's leading axis is split evenly across the first ``n_devices``
    local devices (``shard_map``), each running its own pool on its part; ``n_valid`` is then a
    ``(n_devices,)`` array, the valid count of each part.
    """

    def run(n_valid, *args):
        shared, batch = args[:n_shared], args[n_shared:]
        n = _batch_length(batch)
        if lanes_last:  # the functions take whole lanes, lane axis last
            v_init = functools.partial(init, *shared)
            v_step = functools.partial(step, *shared)
            v_finish = lambda *el_c: jax.tree.map(  # noqa: E731
                lambda r: jnp.moveaxis(r, -1, 0), finish(*shared, *el_c)
            )
        else:
            v_init = jax.vmap(lambda *el: init(*shared, *el))
            v_step = jax.vmap(lambda *el_c: step(*shared, *el_c))
            v_finish = jax.vmap(lambda *el_c: finish(*shared, *el_c))

        def load(index):
            element = jax.tree.map(lambda a: a[jnp.minimum(index, n - 1)], batch)
            if lanes_last:
                element = jax.tree.map(lambda a: jnp.moveaxis(a, 0, -1), element)
            return element, v_init(*element)

        def pick(mask, new, old):  # per lane: mask (lanes,) against the lane axis
            def one(x, y):
                m = mask if lanes_last else mask.reshape(-1, *(1,) * (x.ndim - 1))
                return jnp.where(m, x, y)

            return jax.tree.map(one, new, old)

        def advance(lane, _):  # one step of every lane; a finished lane holds its carry
            element, carry, done, t = lane
            new_carry, new_done = v_step(*element, carry)
            carry = pick(done, carry, new_carry)
            t = t + (~done).astype(jnp.int32)
            return (element, carry, done | new_done | (t >= max_steps), t), None

        def refill(pool):  # results of the finished lanes out, the next elements in
            index, element, carry, done, t, taken, out = pool
            (element, carry, done, t), _ = jax.lax.scan(
                advance, (element, carry, done, t), None, length=refill_every
            )
            finished = done & (index < n_valid)
            slot = jnp.where(finished, index, n)  # row n: a scratch row for the others
            out = jax.tree.map(lambda o, r: o.at[slot].set(r), out, v_finish(*element, carry))
            index = jnp.where(finished, taken + jnp.cumsum(finished, dtype=jnp.int32) - 1, index)
            new_element, new_carry = load(index)
            element, carry = pick(finished, new_element, element), pick(finished, new_carry, carry)
            done, t = done & ~finished, jnp.where(finished, 0, t)
            return index, element, carry, done, t, taken + jnp.sum(finished, dtype=jnp.int32), out

        index = jnp.arange(lanes, dtype=jnp.int32)
        element, carry = load(index)
        shapes = jax.eval_shape(v_finish, *element, carry)
        out = jax.tree.map(lambda s: jnp.zeros((n + 1, *s.shape[1:]), s.dtype), shapes)
        start = (index, element, carry, index >= n_valid, jnp.zeros(lanes, jnp.int32), jnp.int32(lanes), out)
        final = jax.lax.while_loop(lambda pool: jnp.any(pool[0] < n_valid), refill, start)
        return jax.tree.map(lambda o: o[:n], final[-1])

    if n_devices == 1:
        return jax.jit(run)
    mesh = Mesh(np.array(jax.local_devices()[:n_devices]), ("devices",))
    split, whole = PartitionSpec("devices"), PartitionSpec()
    return jax.jit(
        jax.shard_map(
            lambda n_valid, *args: run(n_valid[0], *args),
            mesh=mesh,
            in_specs=(split, *(whole,) * n_shared, *(split,) * n_batched),
            out_specs=split,
            check_vma=False,  # the pools share nothing: no collectives, a while_loop of its own each
        )
    )


def map_pooled(
    init: Callable[..., Any],
    step: Callable[..., Any],
    finish: Callable[..., Any],
    *batch: Any,
    shared: Sequence[Any] = (),
    max_steps: int,
    lanes: int = 256,
    refill_every: int = 1,
    chunk_size: int = 10_000,
    devices: int | None = None,
    lanes_last: bool = False,
) -> Any:
    """Run variable-length episodes, one per element along axis 0 of ``batch``, on a pool of ``lanes``
    vmapped lanes that are refilled as their episodes end; the results as NumPy.

    An episode is ``carry = init(*shared, *element)``, then ``carry, done = step(*shared, *element,
    carry)`` until ``done`` (or ``max_steps`` steps), then ``finish(*shared, *element, carry)``. Where
    one vmapped batch runs every element until the slowest one is done, the pool moves the next
    element into a lane as soon as its episode ends (checked every ``refill_every`` steps), so the work
    is about the total number of steps rather than the batch size times the longest episode. Elements
    must not depend on each other or on the order they run in: each is a pure function of its own
    element (e.g. its own PRNG key), so the result equals a plain vmap of the same episode.

    Chunks of ``chunk_size`` elements (the last padded) reuse one compiled executable, as in
    :func:`map_chunked`; the results of padding elements are discarded. A chunk smaller than ``lanes``
    runs on one lane
    per element. ``devices`` (default: every local device, see :func:`use_cpu_cores`) splits each chunk
    evenly, one pool of ``lanes`` per device, running in parallel.

    ``lanes_last``: the three functions are written for a whole pool instead of one element, with the
    lane axis last on every element leaf, carry leaf and result leaf (an element leaf ``(m,)`` arrives
    as ``(m, lanes)``). On the CPU, reductions over a short axis of an episode (e.g. over goals) are
    then vectorised across lanes, where a vmapped ``(lanes, m)`` layout reduces along rows.

    The results equal each episode run alone up to float rounding: XLA may order a reduction
    differently for a pool than for one episode, or for pools of different sizes. Where an episode
    branches on a comparison of such sums, a rounding difference can change its path.
    """
    n = _batch_length(batch)
    n_devices = jax.local_device_count() if devices is None else devices
    for name, value in (
        ("max_steps", max_steps),
        ("lanes", lanes),
        ("refill_every", refill_every),
        ("chunk_size", chunk_size),
        ("devices", n_devices),
    ):
        _check_count(name, value)
    if not isinstance(lanes_last, bool):
        raise InvalidParameter("lanes_last", lanes_last, "must be True or False")
    if n_devices > jax.local_device_count():
        raise InvalidParameter("devices", devices, f"at most the {jax.local_device_count()} local devices")
    n_devices = min(n_devices, n)
    part = -(-min(chunk_size, n) // n_devices)  # elements per device and chunk
    size = part * n_devices
    run = pooled(
        init,
        step,
        finish,
        len(shared),
        len(batch),
        min(lanes, part),
        max_steps,
        refill_every,
        n_devices,
        lanes_last,
    )
    pieces = []
    for start in range(0, n, size):
        stop = min(start + size, n)
        index = np.minimum(np.arange(start, start + size), stop - 1)
        chunk = jax.tree.map(lambda a, index=index: jnp.asarray(a)[index], batch)
        valid = np.clip(stop - start - part * np.arange(n_devices), 0, part).astype(np.int32)
        out = run(jnp.asarray(valid if n_devices > 1 else valid[0]), *shared, *chunk)
        pieces.append(jax.tree.map(lambda a, count=stop - start: np.asarray(a)[:count], out))
    return jax.tree.map(lambda *parts: np.concatenate(parts, axis=0), *pieces)


def use_cpu_cores(n: int | None = None) -> int:
    """Expose ``n`` CPU cores (default: all) as ``n`` JAX CPU devices, so that :func:`map_pooled` runs one
    pool per core; returns the device count. XLA runs one small-array computation on one core, so a
    single device leaves the other cores idle.

    Call it before JAX first runs anything (it sets ``jax_num_cpu_devices``, which is read when the
    backend starts); afterwards, or with a GPU or TPU backend, it changes nothing. The ErrP benchmark
    calls it; the command line does not (``docs/errp.md``).
    """
    count = (os.cpu_count() or 1) if n is None else n
    _check_count("n", count)
    if jax.config.jax_platforms in (None, "", "cpu"):
        try:
            jax.config.update("jax_num_cpu_devices", count)
        except RuntimeError:  # the backend has started: keep its devices
            pass
    return jax.local_device_count()


#: The XLA:CPU flag that makes MJX on a CPU 6-8x faster at batch 1 and 10-300x at batch 256-4,096 with
#: the pinned jax 0.10.2 and mujoco-mjx 3.17 (XLA's loop emitter instead of its fusion emitters), and the
#: MI filters 3-6x, the ErrP pools 1.1-1.5x slower: opt-in, through :func:`mjx_cpu_flags`. Issue 14's
#: second flag, ``--xla_cpu_experimental_ynn_fusion_type=``, adds nothing measurable to MJX, and with
#: both MJX hangs at batch 4,096 (``docs/physics.md``, ``benchmarks/bench_xla_flags.py``).
MJX_CPU_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)


def mjx_cpu_flags() -> bool:
    """Append :data:`MJX_CPU_FLAGS` to ``XLA_FLAGS`` for this process, for a process whose time goes to
    MJX on the CPU; returns False when it came too late to change anything.

    XLA reads ``XLA_FLAGS`` once, when JAX starts its backend: call it before JAX first runs anything
    (importing jax and bcijax is fine). Afterwards it changes nothing and returns False. A flag that
    ``XLA_FLAGS`` already sets, to any value, is left as it is. The flags apply to every computation of
    the process, and slow the MI filters 3-6x and the ErrP pools 1.1-1.5x (``docs/physics.md``), so the
    command line and the library never call it on their own.
    """
    try:
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):  # another JAX: assume not started
        started = False
    if started:
        return False
    current = os.environ.get("XLA_FLAGS", "").split()
    names = {flag.split("=", 1)[0] for flag in current}
    missing = [flag for flag in MJX_CPU_FLAGS if flag.split("=", 1)[0] not in names]
    if missing:
        os.environ["XLA_FLAGS"] = " ".join([*current, *missing])
    return True
