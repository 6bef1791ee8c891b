"""Parameter files: typed parameter pytrees to and from TOML, every mistake a named error.

A file holds one *document* (:mod:`bcijax.documents` defines the kinds): the top-level keys ``kind``
(which document), ``dtype`` (``"float32"`` or ``"float64"``: the dtype of the real leaves),
``bcijax`` (the version that wrote it; informational), a ``[config]`` table of static choices (what
changes shapes or code paths) and one table per field of the kind's parameter pytree, nested as the
pytree is (``[cascade.direction]``). Key names are the pytrees' field names, units included
(``dt_s``, ``clearance_m``).

Loading checks, in this order, and raises :class:`ParamFileError` naming the file, the key path, the
value and the rule at the first mistake:

1. TOML syntax (with the line and column ``tomllib`` reports);
2. unknown keys, at every level (with the nearest valid name);
3. missing keys and missing sections (every key is required: nothing is silently defaulted);
4. types: a real leaf takes integers or floats (not booleans, not strings), an integer leaf integers,
   a flag ``true``/``false``; arrays as (nested) TOML arrays;
5. each field's range and shape and each cross-field rule, by the type's
   :class:`~bcijax.params.ParamSpec`, then the kind's cross-section rules.

Writing uses ``tomli-w``; a float32 leaf is written as the shortest decimal that reads back to the same
float32, so ``load(dump(doc))`` gives leaves equal bit for bit (and of the same dtype).
"""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import tomli_w

from bcijax.errors import BcijaxError, InvalidParameter
from bcijax.params import Flag, Integer, Nested, ParamSpec, Real, UnknownKey

DTYPES = {"float32": jnp.float32, "float64": jnp.float64}


class ParamFileError(BcijaxError):
    """A parameter file breaks a rule. Attributes: ``file``, ``path`` (dotted key path), ``value``,
    ``rule``."""

    def __init__(self, file: str, path: str, value: object, rule: str):
        self.file, self.path, self.value, self.rule = file, path, value, rule
        shown = "" if value is NO_VALUE else f" = {value!r}"
        where = f"key {path!r}{shown}" if path else "the file"
        super().__init__(f"{file}: {where}: {rule}")


#: A ParamFileError without a value (an unknown or missing key, a syntax error)
NO_VALUE = object()


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _is_real(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _check_type(file: str, path: str, kind: Real | Integer | Flag, value: object) -> None:
    """Every scalar in ``value`` (a scalar or nested lists) has the TOML type the leaf needs."""
    want = {
        Real: (_is_real, "a number (integer or float)"),
        Integer: (lambda x: isinstance(x, int) and not isinstance(x, bool), "an integer"),
        Flag: (lambda x: isinstance(x, bool), "a boolean (true or false)"),
    }[type(kind)]
    stack = [value]
    while stack:
        item = stack.pop()
        if isinstance(item, list):
            stack.extend(item)
        elif not want[0](item):
            rule = f"must be {want[1]}" + (" or an array of them" if kind.shape else "")
            raise ParamFileError(file, path, value, f"wrong type {type(item).__name__}: {rule}")


def _as_leaf_value(kind: Real | Integer | Flag, value: object) -> object:
    """An empty TOML array as an array of the field's fixed trailing shape (``[]`` for ``(0, 3)``)."""
    if isinstance(value, list) and len(value) == 0 and len(kind.shape) > 1:
        fixed = tuple(1 if n is None else n for n in kind.shape[1:])
        return np.zeros((0, *fixed))
    return value


def tree_from_mapping(
    spec_of: Callable[[type], ParamSpec],
    cls: type,
    mapping: object,
    dtype: jnp.dtype = jnp.float32,
    file: str = "<mapping>",
    path: str = "",
) -> Any:
    """The validated ``cls`` pytree of ``mapping`` (a TOML table), nested tables for nested fields."""
    if not isinstance(mapping, Mapping):
        raise ParamFileError(file, path, mapping, f"must be a table (section) of {cls.__name__}")
    spec = spec_of(cls)
    try:
        spec.check_keys(mapping, path)
    except UnknownKey as exc:
        raise ParamFileError(file, _join(path, exc.key), NO_VALUE, unknown_key_rule(exc)) from None
    values: dict[str, object] = {}
    for name in spec.names:
        kind = spec.fields[name]
        where = _join(path, name)
        if name not in mapping:
            what = "section" if isinstance(kind, Nested) else "key"
            raise ParamFileError(file, where, NO_VALUE, f"missing required {what} of {cls.__name__}")
        value = mapping[name]
        if isinstance(kind, Nested):
            values[name] = tree_from_mapping(spec_of, kind.cls, value, dtype, file, where)
        else:
            if isinstance(value, Mapping):
                raise ParamFileError(file, where, NO_VALUE, "must be a value, not a table")
            _check_type(file, where, kind, value)
            values[name] = _as_leaf_value(kind, value)
            if np.ndim(values[name]) != len(kind.shape):  # a file holds one parameter set, no batch axes
                want = "a scalar" if not kind.shape else f"an array of {len(kind.shape)} dimension(s)"
                raise ParamFileError(file, where, value, f"must be {want} (a file holds one parameter set)")
            if isinstance(kind, Real):  # a finite number can overflow the file's dtype (1e300 in float32)
                big = np.abs(np.asarray(values[name], np.float64)) > np.finfo(dtype).max
                if np.any(big):
                    raise ParamFileError(
                        file, where, value, f"overflows {np.dtype(dtype).name} (the file's dtype)"
                    )
    try:
        tree = spec.build(values, dtype)
    except InvalidParameter as exc:
        names = [n.strip() for n in exc.name.split(",")]
        shown = ", ".join(_join(path, n) for n in names)
        raise ParamFileError(file, shown, exc.value, exc.rule) from None
    return tree


def unknown_key_rule(exc: UnknownKey) -> str:
    """The rule an unknown key breaks, with the nearest valid name."""
    near = difflib.get_close_matches(exc.key, exc.valid, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"unknown key{hint} (valid keys: {', '.join(exc.valid)})"


def _plain(leaf: object) -> object:
    """A leaf as TOML-ready Python values; float32 as the shortest decimal that reads back exactly."""
    arr = np.asarray(jax.device_get(leaf))
    if arr.dtype == np.float32:
        return np.vectorize(lambda x: float(str(np.float32(x))), otypes=[object])(arr).tolist()
    return arr.tolist()


def tree_to_mapping(spec_of: Callable[[type], ParamSpec], tree: Any) -> dict[str, object]:
    """Nested plain-Python tables of a parameter pytree (the inverse of :func:`tree_from_mapping`)."""
    spec = spec_of(type(tree))
    out: dict[str, object] = {}
    for name in spec.names:
        value = getattr(tree, name)
        if isinstance(spec.fields[name], Nested):
            out[name] = tree_to_mapping(spec_of, value)
        else:
            out[name] = _plain(value)
    return out


def read_toml(path: str | Path) -> dict[str, object]:
    """A TOML file as a dict; :class:`ParamFileError` for a missing file or a syntax error."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamFileError(str(path), "", NO_VALUE, f"cannot be read ({exc.strerror})") from None
    return parse_toml(text, str(path))


def parse_toml(text: str, file: str = "<string>") -> dict[str, object]:
    """TOML text as a dict; :class:`ParamFileError` naming the line and column of a syntax error."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParamFileError(file, "", NO_VALUE, f"is not valid TOML: {exc}") from None


def _compact(tokens: list[str]) -> str:
    """tomli-w's one-token-per-line array (without its opening bracket) as one line."""
    text = "[" + " ".join(tokens)
    return re.sub(r",\s*\]", "]", re.sub(r"\[\s+", "[", text)).rstrip(",")


def dumps(mapping: Mapping[str, object], width: int = 100) -> str:
    """TOML text of plain nested tables (tomli-w), numeric arrays on one line where they fit ``width``
    (else one line per row)."""
    lines, out = tomli_w.dumps(mapping).splitlines(), []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.endswith("= ["):
            out.append(line)
            i += 1
            continue
        depth, j, rows, row = 1, i + 1, [], []
        while depth and j < len(lines):
            item = lines[j].strip()
            depth += item.count("[") - item.count("]")
            row.append(item)
            if depth == 1 or depth == 0:
                rows.append(row)
                row = []
            j += 1
        tokens = [t for r in rows for t in r]
        one = line[:-1] + _compact(tokens[:-1]) + "]"
        nested = any(r[0] == "[" for r in rows[:-1])
        if len(one) <= width:
            out.append(one)
        elif nested:  # one line per row
            out.append(line)
            out.extend("    " + _compact(r[1:]) + "," for r in rows[:-1])
            out.append("]")
        else:  # a long vector: tomli-w's one element per line
            out.extend(lines[i:j])
        i = j
    return "\n".join(out) + "\n"
