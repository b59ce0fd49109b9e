"""Small I/O helpers shared by the CLI, the report and the derivations.

- :func:`to_jsonable`: numpy arrays -> nested lists (row-major), complex -> ``[re, im]``,
  SymPy expressions -> strings that ``sympy.sympify`` parses, as the CLI contract requires.
- :func:`resolve_params`: defaults + ``--set`` overrides, each checked against its domain.
- :func:`prepare_out_dir`: never write into a non-empty folder unless forced.
- :class:`Result`: what a problem's ``solve`` returns — the answers (a dict) plus ``data``, the
  arrays behind the report's figures, which are never serialised.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .errors import OutputExistsError, ParameterError
from .model import check_value


class Result(dict):
    """The answers of a problem's ``solve``: a dict (what the CLI serialises) with ``.data``.

    ``data`` holds what ``solve`` computed that the report needs but the JSON must not carry
    (trajectories, per-run errors of a Monte Carlo, ...), so that ``report(result)`` draws its
    figures from it instead of simulating again. It is an attribute, not a key: ``to_jsonable``,
    ``json`` and ``dict(result)`` see only the answers.
    """

    def __init__(self, *args, data=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.data = dict(data or {})

    def __reduce__(self):  # pickle/copy keep the data
        return (self.__class__, (dict(self),), {"data": self.data})


def to_jsonable(obj):
    """Convert results to JSON types: arrays to lists, complex to [re, im], SymPy to str."""
    import sympy

    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return [float(obj.real), float(obj.imag)]
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, sympy.Basic):
        if isinstance(obj, sympy.Matrix) or getattr(obj, "is_Matrix", False):
            return [[to_jsonable(e) for e in obj.row(i)] for i in range(obj.rows)]
        if obj.is_number and obj.is_real and not obj.free_symbols:
            return float(obj)
        return str(obj)
    if obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "as_dict"):
        return to_jsonable(obj.as_dict())
    return str(obj)


def resolve_params(spec, overrides=None, strict=True):
    """Merge ``overrides`` into the defaults of ``spec`` and check every value.

    ``spec`` maps name -> (default, domain, unit, doc) with domain as in
    :func:`gnc_sym.model.check_value`. Unknown names raise :class:`ParameterError` when strict.
    """
    overrides = dict(overrides or {})
    if strict:
        for k in overrides:
            if k not in spec:
                raise ParameterError(k, f"unknown parameter (known: {', '.join(spec)})")
    out = {}
    for name, (default, domain, *_rest) in spec.items():
        out[name] = check_value(name, overrides.get(name, default), domain)
    return out


def prepare_out_dir(path, force=False):
    """Create ``path`` if needed; refuse a non-empty folder unless ``force`` (returns a Path)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputExistsError(f"output '{p}' exists and is not a folder")
    if p.is_dir() and any(p.iterdir()) and not force:
        raise OutputExistsError(f"output folder '{p}' is not empty; use --force to write into it")
    p.mkdir(parents=True, exist_ok=True)
    return p


def refuse_existing_file(path, force=False):
    """Raise unless ``path`` does not exist or ``force`` is set."""
    if os.path.exists(path) and not force:
        raise OutputExistsError(f"file '{path}' exists; use --force to overwrite it")
