"""Reading pickled `.npy` files without running their code.

`np.load(..., allow_pickle=True)` unpickles, and a pickle can call any function it names. The
datasets of several sources (the method's kitchen data, COG/RoboVerse) are `np.save`d Python
objects, so they are read here with an unpickler that admits only numpy arrays, dtypes and
scalars and plain containers; anything else is refused with the name it asked for.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from viva_lerobot.errors import SourceError

# (module, name) pairs a numpy array pickle needs; numpy 2 moved numpy.core to numpy._core.
_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("collections", "OrderedDict"),
}


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler whose only callables are numpy's array/dtype/scalar constructors."""

    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED or (module == "numpy.dtypes" and name.endswith("DType")):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}: only numpy arrays and plain "
                                     "containers are allowed in a dataset file")


def restricted_loads(data: bytes):
    return RestrictedUnpickler(io.BytesIO(data)).load()


def load_npy(path: str | Path):
    """The object in a `.npy` file: a plain array as is, an object array (np.save of a dict or a list)
    unpickled with `RestrictedUnpickler` (a 0-d object array gives the object itself)."""
    path = Path(path)
    if not path.is_file():
        raise SourceError(path, "file not found")
    try:
        with open(path, "rb") as f:
            version = np.lib.format.read_magic(f)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read_header is None:
                raise ValueError(f"unsupported .npy format version {version}")
            _, _, dtype = read_header(f)
            if not dtype.hasobject:
                f.seek(0)
                return np.load(f, allow_pickle=False)
            obj = RestrictedUnpickler(f).load()
    except pickle.UnpicklingError as e:
        raise SourceError(path, str(e)) from e
    except (ValueError, EOFError, OSError, AttributeError, ImportError, IndexError, TypeError) as e:
        raise SourceError(path, f"not a readable .npy file ({type(e).__name__}: {e})") from e
    if isinstance(obj, np.ndarray) and obj.dtype.hasobject and obj.shape == ():
        return obj.item()
    return obj
