"""The one place where batching, chunking and device transfer happen.

Library functions are written for one trial; :func:`map_chunked` vmaps such a function over the leading
axis of its batched arguments (shared arguments are broadcast) and runs it in fixed-size chunks, so
memory stays bounded and every chunk reuses one compiled executable (the last chunk is padded, never a
new shape).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from bcijax.errors import InvalidParameter


@functools.lru_cache(maxsize=64)
def batched(
    fn: Callable[..., Any], n_shared: int, n_batched: int, sub_batch: int | None = None
) -> Callable[..., Any]:
    """``jit(vmap(fn))`` over ``fn(*shared, *batched)``, cached so repeated calls share one compilation.

    With ``sub_batch``, the jitted call runs ``lax.map`` over sub-batches of that many vmapped elements
    (the batch length must be a multiple of it): a ``while_loop`` inside ``fn`` then stops per
    sub-batch, when its own slowest element is done, instead of when the slowest of the whole batch is.
    """
    mapped = jax.vmap(fn, in_axes=(None,) * n_shared + (0,) * n_batched)
    if sub_batch is None:
        return jax.jit(mapped)

    def run(*args):
        shared, batch = args[:n_shared], args[n_shared:]
        split = jax.tree.map(lambda a: a.reshape(-1, sub_batch, *a.shape[1:]), batch)
        out = jax.lax.map(lambda b: mapped(*shared, *b), split)
        return jax.tree.map(lambda a: a.reshape(-1, *a.shape[2:]), out)

    return jax.jit(run)


def map_chunked(
    fn: Callable[..., Any],
    *batch: Any,
    shared: Sequence[Any] = (),
    chunk_size: int = 1024,
    progress: str | None = None,
    sub_batch: int | None = None,
) -> Any:
    """``fn(*shared, *element)`` for every element along axis 0 of the ``batch`` pytrees, as NumPy.

    ``shared`` arguments (e.g. parameters common to all trials) are traced, not baked in, so new values
    reuse the compiled function. The batch runs in chunks of ``chunk_size``, the last one padded by
    repeating its final element. ``progress`` names a progress bar on stderr (``None``: no bar).
    ``sub_batch`` (see :func:`batched`) rounds the chunk up to a multiple of it.
    """
    leaves = jax.tree.leaves(batch)
    if not leaves:
        raise InvalidParameter("batch", batch, "must contain at least one array with a leading batch axis")
    n = int(np.shape(leaves[0])[0]) if np.ndim(leaves[0]) else 0
    for leaf in leaves:
        if np.ndim(leaf) == 0 or np.shape(leaf)[0] != n:
            raise InvalidParameter(
                "batch", np.shape(leaf), f"every leaf needs the same leading batch axis ({n})"
            )
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise InvalidParameter("chunk_size", chunk_size, "must be a positive integer")
    if n == 0:
        raise InvalidParameter("batch", n, "the batch must not be empty")

    if sub_batch is not None and (
        isinstance(sub_batch, bool) or not isinstance(sub_batch, int) or sub_batch < 1
    ):
        raise InvalidParameter("sub_batch", sub_batch, "must be a positive integer or None")
    size = min(chunk_size, n)
    if sub_batch is not None:
        sub_batch = min(sub_batch, size)
        size = -(-size // sub_batch) * sub_batch
    run = batched(fn, len(shared), len(batch), sub_batch)
    pieces = []
    bar = tqdm(range(0, n, size), desc=progress, unit="chunk", disable=progress is None, leave=False)
    for start in bar:
        stop = min(start + size, n)
        index = np.minimum(np.arange(start, start + size), stop - 1)
        chunk = jax.tree.map(lambda a, index=index: jnp.asarray(a)[index], batch)
        out = run(*shared, *chunk)
        pieces.append(jax.tree.map(lambda a, count=stop - start: np.asarray(a)[:count], out))
    return jax.tree.map(lambda *parts: np.concatenate(parts, axis=0), *pieces)
