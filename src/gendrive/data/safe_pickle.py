"""A restricted unpickler: the only way gendrive loads a pickle.

`pickle.load` can run arbitrary code. This unpickler resolves only an allow-list of globals: numpy's array
reconstruction (protocol 5's `_frombuffer` included), a few builtins and collections, and (mapped to `dict`) the
`dict` subclasses that MetaDrive / ScenarioNet and NAVSIM write. Anything else raises `pickle.UnpicklingError`
naming the refused global.

`first_opcode` / `pickles_a_dict` tell what a pickle's top-level object is from its first bytes without loading
anything (`pickletools.genops` only parses opcodes), so that a reader's `claims` can skip other pickles cheaply.
"""

from __future__ import annotations

import builtins
import collections
import importlib
import io
import pickle
import pickletools
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

_NUMPY_RECONSTRUCT = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}
# Arrays pickled with protocol 5 (OpenScene writes its log pickles with pickle.HIGHEST_PROTOCOL) are rebuilt by
# numpy's `_frombuffer(buffer, dtype, shape, order)`, which only wraps bytes in an array of a plain dtype
# (numpy refuses object dtypes from a buffer).
_NUMPY_FROMBUFFER = {("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer")}
_BUILTINS = {
    "dict",
    "list",
    "tuple",
    "set",
    "frozenset",
    "int",
    "float",
    "complex",
    "str",
    "bytes",
    "bytearray",
    "bool",
    "slice",
    "range",
}
_COLLECTIONS = {"OrderedDict", "defaultdict", "deque"}
# Module prefixes whose classes are plain dict subclasses in the formats we read (ScenarioDescription).
_DICT_LIKE_PREFIXES = ("metadrive.", "scenarionet.")


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler that refuses every global outside the allow-list above."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _NUMPY_RECONSTRUCT:
            if module == "numpy":
                return getattr(np, name)
            return getattr(_numpy_multiarray(), name)
        if (module, name) in _NUMPY_FROMBUFFER:
            return _numpy_numeric()._frombuffer
        if module == "numpy.dtypes" and name.endswith("DType"):
            return getattr(np.dtypes, name)
        if module == "builtins" and name in _BUILTINS:
            return getattr(builtins, name)
        if module == "collections" and name in _COLLECTIONS:
            return getattr(collections, name)
        if module.startswith(_DICT_LIKE_PREFIXES):
            return dict
        raise pickle.UnpicklingError(f"refused to load global {module}.{name} (not on gendrive's allow-list)")


def _numpy_multiarray() -> Any:
    """numpy's multiarray module (`numpy._core` since numpy 2, `numpy.core` before)."""
    try:
        return importlib.import_module("numpy._core.multiarray")
    except ImportError:  # numpy < 2
        return importlib.import_module("numpy.core.multiarray")


def _numpy_numeric() -> Any:
    """numpy's numeric module (`numpy._core` since numpy 2, `numpy.core` before)."""
    try:
        return importlib.import_module("numpy._core.numeric")
    except ImportError:  # numpy < 2
        return importlib.import_module("numpy.core.numeric")


def first_opcode(head: bytes) -> tuple[str, Any] | None:
    """The first opcode of a pickle after PROTO and FRAME (the one that starts its top-level object) and its
    argument, parsed from the pickle's first bytes; None when `head` does not start like a pickle."""
    try:
        for op, arg, _ in pickletools.genops(head):
            if op.name not in ("PROTO", "FRAME"):
                return op.name, arg
    except ValueError:  # an unknown opcode, or `head` ends inside the first ones
        pass
    return None


def pickles_a_dict(head: bytes) -> bool:
    """True when a pickle's top-level object is a dict (EMPTY_DICT, protocols 1 and up) or an instance of one of
    the dict subclasses `RestrictedUnpickler` maps to dict (its class is the first thing pickled: GLOBAL, or the
    module name for STACK_GLOBAL), judged from the pickle's first bytes `head`."""
    first = first_opcode(head)
    if first is None:
        return False
    name, arg = first
    return name == "EMPTY_DICT" or (isinstance(arg, str) and arg.startswith(_DICT_LIKE_PREFIXES))


def safe_load(file: BinaryIO | bytes | str | Path) -> Any:
    """Load a pickle through `RestrictedUnpickler` from a file object, bytes, or a path."""
    if isinstance(file, (str, Path)):
        with open(file, "rb") as fh:
            return RestrictedUnpickler(fh).load()
    if isinstance(file, bytes):
        return RestrictedUnpickler(io.BytesIO(file)).load()
    return RestrictedUnpickler(file).load()
