"""Reading `.npy` files that hold pickled Python objects without letting them run code.

`np.save` of a list of dicts (COG's and RoboVerse's trajectory files) or of a dict (the method's
Franka Kitchen data) writes an object array, and
`np.load(..., allow_pickle=True)` would unpickle it with the full pickle machinery: a crafted
file could then call any function (`os.system`, `builtins.exec`, ...). `load_npy` parses the
`.npy` header itself (numpy's own header reader, which only evaluates Python literals) and
unpickles the payload with `RestrictedUnpickler`, which resolves only the globals that numpy
array reconstruction needs (ndarray, dtype, numpy scalars) and a few plain builtin types; every
other global is refused before anything is called. Plain containers and scalars (dict, list,
tuple, str, int, float, bool, None, bytes) are pickle opcodes and need no global at all.

    data = load_npy("pickplace_prior.npy")   # numpy object array of trajectory dicts
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from viva_lerobot.errors import SourceError

# (module, name) pairs a numpy pickle may name; numpy 1.x writes numpy.core.*, numpy 2.x numpy._core.*.
_NUMPY_GLOBALS = {
    ("multiarray", "_reconstruct"),  # ndarray.__reduce__
    ("multiarray", "scalar"),  # numpy scalars (np.float64(1.0), np.bool_(True), ...)
    ("numeric", "_frombuffer"),  # arrays pickled with protocol 5
}
ALLOWED_GLOBALS = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    *((f"{pkg}.{mod}", name) for pkg in ("numpy.core", "numpy._core") for mod, name in _NUMPY_GLOBALS),
    ("builtins", "set"),
    ("builtins", "frozenset"),
    ("builtins", "complex"),
    ("builtins", "bytearray"),
    ("builtins", "slice"),
    ("collections", "OrderedDict"),
}


class UnsafePickle(pickle.UnpicklingError):
    """The pickle names a global outside ALLOWED_GLOBALS (loading it could run code)."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        super().__init__(f"{module}.{name}")


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only ALLOWED_GLOBALS: numpy arrays, dtypes, scalars, plain builtins."""

    def find_class(self, module: str, name: str):
        # numpy >= 1.25 pickles a dtype through its class in numpy.dtypes (Float32DType, ...).
        dtype_class = module == "numpy.dtypes" and name.endswith("DType")
        if (module, name) not in ALLOWED_GLOBALS and not dtype_class:
            raise UnsafePickle(module, name)
        if module.startswith("numpy.core.") and int(np.__version__.split(".")[0]) >= 2:
            module = "numpy._core." + module.removeprefix("numpy.core.")  # numpy.core is a deprecated alias
        return super().find_class(module, name)

    def persistent_load(self, pid):
        raise pickle.UnpicklingError("persistent ids are not allowed")


def restricted_loads(data: bytes):
    """`pickle.loads` through `RestrictedUnpickler`."""
    return RestrictedUnpickler(io.BytesIO(data)).load()


def load_npy(path: str | Path) -> np.ndarray:
    """The array in a `.npy` file; object arrays are unpickled with `RestrictedUnpickler`
    (`np.save` of one dict gives a 0-d object array: `load_npy(path).item()` is the dict).

    Raises SourceError (naming the file) for a missing, non-.npy, truncated or unsafe file.
    """
    from numpy.lib import format as npy_format

    path = Path(path)
    if not path.is_file():
        raise SourceError(path, "file not found")
    with open(path, "rb") as f:
        try:
            version = npy_format.read_magic(f)
        except ValueError as e:
            raise SourceError(path, f"not a NumPy .npy file ({e})") from None
        try:
            if version == (1, 0):
                shape, _, dtype = npy_format.read_array_header_1_0(f)
            else:
                shape, _, dtype = npy_format.read_array_header_2_0(f)
        except (ValueError, SyntaxError, EOFError) as e:
            raise SourceError(path, f"corrupt .npy header ({e})") from None
        if not dtype.hasobject:
            try:
                return np.load(path, allow_pickle=False)
            except (ValueError, EOFError, OSError) as e:
                raise SourceError(path, f"cannot read the array: {e}") from None
        try:
            arr = RestrictedUnpickler(f).load()
        except UnsafePickle as e:
            raise SourceError(path, f"refused to unpickle {e.module}.{e.name}: a data file may hold only numpy "
                                    "arrays and plain containers, and loading this one would call other code "
                                    "(nothing was run)") from None
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError,
                MemoryError) as e:
            raise SourceError(path, f"truncated or corrupt pickled data ({type(e).__name__}: {e})") from None
    if not isinstance(arr, np.ndarray):
        raise SourceError(path, f"the pickled payload is a {type(arr).__name__}, not an array")
    if arr.shape != tuple(shape):
        raise SourceError(path, f"the payload's shape {arr.shape} differs from the header's {tuple(shape)}")
    return arr
