"""What every BCI input of the real-time loop is: the :class:`Sample` it delivers, the source protocol,
and the validation each sample passes before the loop may use it.

The loop calls a source once per control period and never blocks on it::

    src.open(timeout_s)        # resolve / connect; InputError naming what was looked for
    samples = src.poll(now_s)  # every sample that arrived since the last poll (possibly none)
    src.close()

Two kinds of stream (``kind``):

* ``"classifier"``: one probability vector per classifier output, ``values`` (n_classes,) in the
  :data:`bcijax.commands.CLASSES_4` order for the 4-class cascade. Validated exactly as the filters
  validate their input (:func:`bcijax.filters.base.vector_is_valid`,
  :func:`bcijax.errors.check_probabilities`): finite, every component in ``[-tol, 1 + tol]``, sum within
  ``tol`` of 1, with the filters' default ``prob_tol = 1e-3``.
* ``"decoder"``: one ErrP decoder score per executed action: ``values`` = ``[p_error]`` (1,), the
  probability that the action was an error, in ``[0, 1]``; ``marker`` = the index of the executed action
  it belongs to (0, 1, 2, ... in execution order). The index must be a whole number ``>= 0``, strictly
  greater than the last valid index of the stream (a duplicate or out-of-order score is refused).
  On the wire (LSL, replay arrays) a decoder sample is the pair ``[action_index, p_error]``.

* ``"pose"``: the object detector's stream, one (3,) position per detection: the grasp point of the
  object in the arm's base frame, m (the frame of the ``pick-place`` file's ``start.object_m``).
  Valid iff finite with every coordinate within :data:`POSE_BOUND_M`.

A sample that fails validation is still delivered, with ``valid = False`` and ``error`` naming the value
and the rule; the loop drops it, so it never becomes a command.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from bcijax.errors import BcijaxError, InvalidParameter, InvalidProbability, check_probabilities

#: The kinds of stream a source can carry.
KINDS = ("classifier", "decoder", "pose")

#: Values per object-pose sample: the object's grasp point (x, y, z) in the arm's base frame, m.
POSE_CHANNELS = 3

#: |coordinate| bound of a pose sample, m: farther than any object either arm can reach.
POSE_BOUND_M = 3.0

#: The filters' default input tolerance (``prob_tol`` of cascade_params, argmax_params, ...).
DEFAULT_PROB_TOL = 1e-3

#: Values per decoder sample on the wire: ``[action_index, p_error]``.
DECODER_WIRE_CHANNELS = 2


class InputError(BcijaxError):
    """A BCI input cannot be opened or read: nothing found, a format mismatch, a lost connection.

    Attributes: ``source`` (what was looked for or read, e.g. ``"LSL stream name='x'"``), ``rule``.
    """

    def __init__(self, source: str, rule: str):
        self.source, self.rule = source, rule
        super().__init__(f"{source}: {rule}")


class Sample(NamedTuple):
    """One input sample as the loop receives it."""

    t_s: float  # arrival / time stamp on the loop's clock, seconds
    values: np.ndarray  # (n_channels,) float64: probabilities (classifier) or [p_error] (decoder)
    valid: bool  # passed validation
    error: str | None  # why not (names the value and the rule), else None
    marker: int | None = None  # decoder scores: index of the executed action this score belongs to


class ClosingSource:
    """``with source: ...`` closes the source on the way out (its ``close`` is idempotent)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@runtime_checkable
class InputSource(Protocol):
    """The protocol every input source follows (LSL inlet, OpenViBE TCP client, replay)."""

    kind: str

    def open(self, timeout_s: float) -> None: ...

    def poll(self, now_s: float) -> list[Sample]: ...

    def close(self) -> None: ...


def check_kind(kind: object) -> str:
    """Return ``kind`` if it is one of :data:`KINDS`, else raise :class:`InvalidParameter`."""
    if kind not in KINDS:
        raise InvalidParameter("kind", kind, f"must be one of {KINDS}")
    return str(kind)


def check_prob_tol(prob_tol: object) -> float:
    """The filters' rule for ``prob_tol``: finite and in [0, 0.5]."""
    if not isinstance(prob_tol, int | float) or not 0.0 <= float(prob_tol) <= 0.5:
        raise InvalidParameter("prob_tol", prob_tol, "must be a number in [0, 0.5] (the filters' range)")
    return float(prob_tol)


def classifier_sample(t_s: float, values: object, n_classes: int, prob_tol: float) -> Sample:
    """Validate one classifier output and wrap it as a :class:`Sample` (never raises on bad values).

    Valid iff it has shape (n_classes,) and passes :func:`bcijax.errors.check_probabilities` with
    ``tol = prob_tol``: finite, every component in ``[-tol, 1 + tol]``, ``|sum - 1| <= tol``.
    """
    x = np.array(values, dtype=np.float64).reshape(-1)
    if x.shape != (n_classes,):
        return Sample(
            float(t_s), x, False, f"x=shape {x.shape} breaks the rule: must have shape ({n_classes},)"
        )
    try:
        check_probabilities("x", x, tol=prob_tol)
    except InvalidProbability as exc:
        return Sample(float(t_s), x, False, str(exc))
    return Sample(float(t_s), x, True, None)


def pose_sample(t_s: float, values: object) -> Sample:
    """Validate one object position (3,) m, base frame (never raises on bad values)."""
    x = np.array(values, dtype=np.float64).reshape(-1)
    if x.shape != (POSE_CHANNELS,):
        return Sample(float(t_s), x, False, f"pose=shape {x.shape} breaks the rule: must have shape (3,)")
    if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= POSE_BOUND_M)):
        rule = f"must be finite with |x|, |y|, |z| <= {POSE_BOUND_M} m (base frame)"
        return Sample(float(t_s), x, False, f"pose={x.tolist()} breaks the rule: {rule}")
    return Sample(float(t_s), x, True, None)


class DecoderValidator:
    """Validates ErrP decoder scores in arrival order; holds the last valid action index.

    ``check(t_s, action_index, p_error)`` -> :class:`Sample` with ``values = [p_error]``. Rules:
    ``p_error`` finite and in [0, 1]; ``action_index`` finite, a whole number, ``>= 0`` and strictly
    greater than the last valid index (no duplicates, no reordering). An invalid sample does not move the
    last index. ``marker`` is the index when it is a whole number ``>= 0``, else None.
    """

    def __init__(self) -> None:
        self.last_index: int | None = None

    def check(self, t_s: float, action_index: object, p_error: object) -> Sample:
        values = np.array([float(p_error)], dtype=np.float64)
        a = float(action_index)
        marker = int(a) if math.isfinite(a) and a == math.floor(a) and a >= 0 else None
        error = None
        if marker is None:
            error = f"action_index={a!r} breaks the rule: must be a whole number >= 0"
        elif self.last_index is not None and marker <= self.last_index:
            what = "a duplicate" if marker == self.last_index else "out of order"
            error = (
                f"action_index={marker} breaks the rule: must be greater than the last index "
                f"{self.last_index} ({what})"
            )
        elif not (math.isfinite(values[0]) and 0.0 <= values[0] <= 1.0):
            error = f"p_error={float(values[0])!r} breaks the rule: must be finite and in [0, 1]"
        if error is None:
            self.last_index = marker
        return Sample(float(t_s), values, error is None, error, marker)


def check_n_channels(kind: str, n_channels: object) -> int:
    """The channel count a ``kind`` stream must have on the wire (decoder: always 2)."""
    if isinstance(n_channels, bool) or not isinstance(n_channels, int | np.integer) or n_channels < 1:
        raise InvalidParameter("n_channels", n_channels, "must be an integer >= 1")
    if kind == "decoder" and n_channels != DECODER_WIRE_CHANNELS:
        raise InvalidParameter(
            "n_channels", n_channels, "a decoder stream has 2 channels on the wire: [action_index, p_error]"
        )
    if kind == "pose" and n_channels != POSE_CHANNELS:
        raise InvalidParameter("n_channels", n_channels, "a pose stream has 3 channels: x, y, z (m)")
    if kind == "classifier" and n_channels < 2:
        raise InvalidParameter("n_channels", n_channels, "a classifier stream has >= 2 classes")
    return int(n_channels)


def default_channels(kind: str) -> int:
    """Wire channels when not given: 4 classes (the cascade) or the decoder pair."""
    return {"decoder": DECODER_WIRE_CHANNELS, "pose": POSE_CHANNELS}.get(kind, 4)


class Validator:
    """Per-stream validation of wire rows: a classifier check or a stateful :class:`DecoderValidator`."""

    def __init__(self, kind: str, n_channels: int, prob_tol: float):
        self.kind, self.n_channels, self.prob_tol = kind, n_channels, prob_tol
        self._decoder = DecoderValidator()

    def __call__(self, t_s: float, row: np.ndarray) -> Sample:
        """Validate one wire row (n_channels,) received at ``t_s``."""
        if self.kind == "classifier":
            return classifier_sample(t_s, row, self.n_channels, self.prob_tol)
        if self.kind == "pose":
            return pose_sample(t_s, row)
        return self._decoder.check(t_s, row[0], row[1])
