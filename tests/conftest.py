"""Shared test set-up: float64 enabled so reference comparisons are exact to rounding.

Float32 behaviour is tested explicitly (parameters built with ``dtype=jnp.float32``), and every
kernel under test is jitted once per module (``lax.scan`` inside ``run``/``simulate`` is jitted).
"""

import jax

jax.config.update("jax_enable_x64", True)
# two CPU devices, so that pooled batches (bcijax.batch.map_pooled) also run split across devices
jax.config.update("jax_num_cpu_devices", 2)
