"""Reading `.npy` files that hold pickled Python objects, safely: no code runs, no memory is misread.

`np.save` of a list of dicts (COG's and RoboVerse's trajectory files) or of a dict (the method's
Franka Kitchen data) writes an object array, and `np.load(..., allow_pickle=True)` would unpickle
it with the full pickle machinery. That is unsafe twice over:

- a crafted file can call any function (`os.system`, `builtins.exec`, ...);
- even numpy's own array constructors are unsafe on crafted arguments: `ndarray.__setstate__`,
  `numpy.ndarray(shape, dtype, buffer)`, `scalar(dtype, data)` and `_frombuffer` accept an
  object dtype together with raw bytes, and the "objects" of the resulting array are then
  pointers taken from the file (reading one is a segfault, or worse).

So allow-listing names is not enough: this module never hands numpy's constructors to the
unpickler. `RestrictedUnpickler.find_class` returns stand-ins of its own that only *record* what
the pickle asks for, and arrays are then built here, from validated pieces, by a few rules that
make memory safety hold by construction:

- a dtype comes only from a descriptor string of a plain kind (bool, integers, floats, complex,
  bytes `S`, text `U`, or object `O`), built with `np.dtype(str)`: no structured or void dtypes,
  no sub-arrays, no datetimes, no metadata; numpy's `dtype.__setstate__` is never called;
- a numeric (or bytes/text) array comes only from a bytes object whose length is checked to be
  exactly `prod(shape) * itemsize` before anything is allocated, and is a fresh array the bytes
  are copied into;
- an object array comes only from a Python list of objects the pickle already built
  (`np.empty(shape, object)`, then filled one element at a time): never from bytes;
- a numpy scalar (`np.float64(1.0)`, ...) only for a numeric, bytes or text dtype from exactly
  `itemsize` bytes.

Anything else (another global, another argument shape, a stand-in used before its state is
given) raises `RefusedPickle`, which `load_npy` reports as one line naming the file. Plain
containers and scalars (dict, list, tuple, str, int, float, bool, None, bytes) are pickle opcodes
and need no global at all.

The `.npy` header is checked against the file before any array is allocated: a plain array's
data must be exactly the header's `prod(shape) * itemsize` bytes; for an object array nothing is
pre-allocated from the header (the pickle's own list decides, and must match the header's shape).
The unpickler itself is CPython's: a length field of the pickle stream that runs past the end of
the data is "truncated" there, never a read outside the data.

    data = load_npy("pickplace_prior.npy")   # numpy object array of trajectory dicts
"""

from __future__ import annotations

import collections
import io
import math
import os
import pickle
import re
from pathlib import Path

import numpy as np

from viva_lerobot.errors import SourceError


class UnsafePickle(pickle.UnpicklingError):
    """The pickle names a global outside the allowed ones (loading it could run code)."""

    def __init__(self, module: str, name: str):
        self.module, self.name = module, name
        super().__init__(f"{module}.{name}")


class RefusedPickle(pickle.UnpicklingError):
    """The pickle names allowed globals but asks for something this module does not build
    (an object array from raw bytes, a structured dtype, a size that does not add up, ...)."""


# --------------------------------------------------------------------------- dtypes

# Kind letter -> the item sizes (bytes) np.dtype(kind + size) gives a plain type for; S and U carry
# their size in the dtype's state instead (any positive length).
_NUMERIC_SIZES = {"b": (1,), "i": (1, 2, 4, 8), "u": (1, 2, 4, 8), "f": (2, 4, 8, 12, 16), "c": (8, 16, 24, 32)}
_DATA_KINDS = frozenset("biufcSU")  # kinds an array may be built from bytes with
_DESCR = re.compile(r"([biufcSUO])([0-9]{0,9})")  # what numpy's dtype.__reduce__ writes: 'f8', 'U3', 'O8'


class _DtypeRecipe:
    """What `numpy.dtype(descr, align, copy)` followed by BUILD(state) asked for; `.dtype` is the
    real dtype once the state has been checked (None before)."""

    __slots__ = ("kind", "size", "dtype")
    __hash__ = None  # unhashable, so a recipe can never hide in a dict key or a set

    def __init__(self, kind: str, size: int):
        self.kind, self.size, self.dtype = kind, size, None

    def __setstate__(self, state):
        if self.dtype is not None:
            raise RefusedPickle("a dtype was given its state twice")
        # numpy >= 1.7 writes (3, byteorder, subarray, names, fields, elsize, alignment, flags),
        # and version 4 adds metadata (only datetimes have it).
        if not (isinstance(state, tuple) and len(state) in (8, 9) and state[0] in (3, 4)):
            raise RefusedPickle(f"unknown dtype state {_short(state)}")
        _, order, subarray, names, fields, elsize, _alignment, _flags = state[:8]
        if subarray is not None or names is not None or fields is not None:
            raise RefusedPickle("a structured or sub-array dtype (only plain numeric, text and object dtypes "
                                "are read)")
        if len(state) == 9 and state[8] is not None:
            raise RefusedPickle("a dtype with metadata")
        if order not in ("<", ">", "|", "="):
            raise RefusedPickle(f"dtype byte order {_short(order)}")
        if not isinstance(elsize, int) or isinstance(elsize, bool):
            raise RefusedPickle(f"dtype item size {_short(elsize)}")
        kind, size = self.kind, self.size
        if kind == "S":
            if elsize != size or size < 1:
                raise RefusedPickle(f"bytes dtype S{size} with item size {elsize}")
            descr = f"S{size}"
        elif kind == "U":
            if elsize != 4 * size or size < 1:
                raise RefusedPickle(f"text dtype U{size} with item size {elsize}")
            descr = f"{order if order in '<>' else '='}U{size}"
        elif kind == "O":
            if size not in (4, 8) or elsize not in (-1, size):
                raise RefusedPickle(f"object dtype O{size} with item size {elsize}")
            descr = "O"
        else:
            if size not in _NUMERIC_SIZES[kind] or elsize not in (-1, size):
                raise RefusedPickle(f"dtype {kind}{size} with item size {elsize}")
            descr = f"{order if order in '<>' and size > 1 else '='}{kind}{size}"
        try:
            dt = np.dtype(descr)
        except TypeError:  # e.g. f12 on a platform whose long double is 16 bytes
            raise RefusedPickle(f"dtype {descr!r} does not exist on this platform") from None
        if dt.kind != kind or dt.fields is not None or dt.subdtype is not None or (kind != "O" and dt.hasobject):
            raise RefusedPickle(f"dtype {descr!r} is not a plain {kind} dtype")  # defensive: the regex allows no more
        self.dtype = dt


def _dtype(descr=None, align=False, copy=True, *extra):
    """Stand-in for `numpy.dtype` (and numpy >= 1.25's dtype classes): records a descriptor string."""
    if extra or not isinstance(descr, str) or align not in (False, 0) or copy not in (True, False, 0, 1):
        raise RefusedPickle(f"numpy.dtype{_short((descr, align, copy, *extra))}")
    m = _DESCR.fullmatch(descr)
    if m is None or (not m.group(2) and m.group(1) != "O"):
        raise RefusedPickle(f"dtype {descr!r} (the dtypes read are bool, integers, floats, complex, bytes, text "
                            "and object)")
    return _DtypeRecipe(m.group(1), int(m.group(2) or np.dtype(object).itemsize))


def _real_dtype(d) -> np.dtype:
    if not isinstance(d, _DtypeRecipe):
        raise RefusedPickle(f"{type(d).__name__} where a dtype belongs")
    if d.dtype is None:
        raise RefusedPickle("a dtype used before its state was given")
    return d.dtype


# --------------------------------------------------------------------------- arrays


def _as_bytes(raw, what: str) -> bytes | bytearray:
    if isinstance(raw, (bytes, bytearray)):
        return raw
    if isinstance(raw, str):  # Python 2 pickles read with encoding="latin1" carry raw data as str
        try:
            return raw.encode("latin1")
        except UnicodeEncodeError:
            raise RefusedPickle(f"{what} is text that is not latin-1 bytes") from None
    raise RefusedPickle(f"{what} is a {type(raw).__name__}, not bytes")


def _check_shape(shape) -> tuple[int, ...]:
    if not isinstance(shape, tuple) or len(shape) > 32:  # numpy's own limit is 64 dimensions
        raise RefusedPickle(f"array shape {_short(shape)}")
    for n in shape:
        if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n < 2**48:
            raise RefusedPickle(f"array shape {_short(shape)}")
    return shape


def _check_values(a: np.ndarray) -> None:
    """Bytes that are not a value of the dtype: numpy would keep them, but they are not data."""
    if not a.size or a.dtype.kind not in "bU":
        return
    flat = a.reshape(-1, order="A")  # a fresh contiguous array: a view in memory order
    if a.dtype.kind == "b" and flat.view(np.uint8).max() > 1:
        raise RefusedPickle("bool data holding bytes other than 0 and 1")
    if a.dtype.kind == "U" and flat.view(np.dtype("u4").newbyteorder(a.dtype.byteorder)).max() > 0x10FFFF:
        raise RefusedPickle("text data holding a value that is not a Unicode character")


def _array_from_bytes(shape, dt: np.dtype, order: str, raw) -> np.ndarray:
    """A fresh array of a plain dtype holding `raw`, whose length must be exactly what the shape says."""
    if dt.kind not in _DATA_KINDS:
        raise RefusedPickle(f"an array of dtype {dt} from raw bytes (object arrays come only from lists)")
    shape = _check_shape(shape)
    raw = _as_bytes(raw, "array data")
    count = math.prod(shape)  # Python ints: no overflow
    if count * dt.itemsize != len(raw):  # checked before anything is allocated
        raise RefusedPickle(f"array data of {len(raw)} bytes for shape {shape} of {dt} "
                            f"({count * dt.itemsize} bytes)")
    if count == 0:
        return np.empty(shape, dt, order=order)
    # frombuffer makes a read-only view of exactly len(raw) bytes; the copy is the array's own
    # (writable, like np.load's), laid out in the order the bytes were written in.
    a = np.frombuffer(raw, dtype=dt, count=count).reshape(shape, order=order).copy(order=order)
    _check_values(a)
    return a


def _object_array(shape, items) -> np.ndarray:
    """An object array filled, in C order, from a list of objects the pickle already built."""
    shape = _check_shape(shape)
    if not isinstance(items, list):
        raise RefusedPickle(f"object array data given as {type(items).__name__} (an object array is read only "
                            "from a list of objects, never from bytes)")
    if len(items) != math.prod(shape):
        raise RefusedPickle(f"object array of shape {shape} with {len(items)} elements")
    flat = np.empty(len(items), dtype=object)
    for i, v in enumerate(items):
        flat[i] = _resolve(v)  # a single-element store keeps the object as it is (no broadcasting of lists)
    return flat.reshape(shape)


class _ArrayRecipe:
    """What `_reconstruct(ndarray, (0,), b'b')` followed by BUILD(state) asked for; `.array` is
    the array once its state has been checked (None before)."""

    __slots__ = ("array",)
    __hash__ = None

    def __init__(self):
        self.array = None

    def __setstate__(self, state):
        if self.array is not None:
            raise RefusedPickle("an array was given its state twice")
        # ndarray.__reduce__ writes (1, shape, dtype, is_fortran, data); numpy also reads the
        # version-less 4-tuple of old pickles.
        if isinstance(state, tuple) and len(state) == 5 and state[0] == 1:
            state = state[1:]
        if not (isinstance(state, tuple) and len(state) == 4):
            raise RefusedPickle(f"unknown array state {_short(state)}")
        shape, dtype, fortran, data = state
        dt = _real_dtype(dtype)
        if type(fortran) not in (bool, int) or fortran not in (0, 1):
            raise RefusedPickle(f"array order flag {_short(fortran)}")
        if dt.kind == "O":
            a = _object_array(shape, data)
            self.array = np.asfortranarray(a) if fortran and a.ndim > 1 else a
        else:
            a = _array_from_bytes(shape, dt, "F" if fortran else "C", data)
            # numpy's __setstate__ swaps data of the other byte order into native order; so does this
            # (protocol 5's _frombuffer keeps the order: see there).
            self.array = a if dt.isnative else a.astype(dt.newbyteorder("="), order="K")


class _Marker:
    """A name the pickle may mention but never call (numpy.ndarray, as _reconstruct's first argument)."""

    __slots__ = ("name",)
    __hash__ = None

    def __init__(self, name: str):
        self.name = name

    def __call__(self, *args, **kwargs):
        raise RefusedPickle(f"a call of {self.name} (arrays are read only through _reconstruct and _frombuffer)")

    def __reduce__(self):
        raise TypeError(f"{self.name} stand-in")


_NDARRAY = _Marker("numpy.ndarray")


def _reconstruct(subtype=None, shape=None, typecode=None, *extra):
    """Stand-in for numpy's `_reconstruct`: an empty recipe that BUILD then fills."""
    if subtype is not _NDARRAY or extra or not isinstance(shape, tuple) or not isinstance(typecode, (bytes, str)):
        raise RefusedPickle(f"_reconstruct{_short((subtype, shape, typecode, *extra))} (only plain ndarrays are read)")
    return _ArrayRecipe()


def _frombuffer(buf=None, dtype=None, shape=None, order=None, axis_order=None, *extra):
    """Stand-in for numpy's `_frombuffer` (pickle protocol 5, data in-band)."""
    if extra or order not in ("C", "F", "K"):
        raise RefusedPickle(f"_frombuffer with order {_short(order)}")
    dt = _real_dtype(dtype)
    shape = _check_shape(shape)
    if order == "K":  # numpy >= 2.2: data of `shape` in C order, then this permutation of its axes
        if not (isinstance(axis_order, tuple) and sorted(axis_order) == list(range(len(shape)))
                and all(type(i) is int for i in axis_order)):
            raise RefusedPickle(f"_frombuffer axis order {_short(axis_order)}")
        return _array_from_bytes(shape, dt, "C", buf).transpose(axis_order)
    if axis_order is not None:
        raise RefusedPickle(f"_frombuffer axis order {_short(axis_order)} with order {order}")
    return _array_from_bytes(shape, dt, order, buf)


def _scalar(dtype=None, data=None, *extra):
    """Stand-in for numpy's `scalar(dtype, data)`: np.float64(1.0), np.bool_(True), np.str_('a')..."""
    dt = _real_dtype(dtype)
    if extra or dt.kind not in _DATA_KINDS:
        raise RefusedPickle(f"a numpy scalar of dtype {dt} (only numeric, bytes and text scalars are read)")
    raw = _as_bytes(data, "scalar data")
    if len(raw) != dt.itemsize:
        raise RefusedPickle(f"a {dt} scalar from {len(raw)} bytes")
    a = np.frombuffer(raw, dtype=dt, count=1)
    _check_values(a)
    return a[0]


def _codecs_encode(obj=None, encoding=None, *extra):
    """Stand-in for `_codecs.encode`: how protocols 0-2 write bytes (`encode(text, 'latin1')`)."""
    if extra or not isinstance(obj, str) or encoding not in ("latin1", "latin-1"):
        raise RefusedPickle(f"_codecs.encode{_short((obj, encoding, *extra))}")
    return _as_bytes(obj, "encoded bytes")


def _bytes(*args):
    """Stand-in for `bytes`: protocols 0-2 write b'' as `bytes()`; never from a size."""
    if args:
        raise RefusedPickle(f"bytes{_short(args)}")
    return b""


def _bytearray(*args):
    """Stand-in for `bytearray`: from bytes (protocols 3, 4) or latin-1 text (0-2), never from a size."""
    if len(args) == 1 and isinstance(args[0], bytes):
        return bytearray(args[0])
    if len(args) == 2 and isinstance(args[0], str) and args[1] in ("latin1", "latin-1"):
        return bytearray(_as_bytes(args[0], "bytearray data"))
    if not args:
        return bytearray()
    raise RefusedPickle(f"bytearray{_short(args)}")


# (module, name) -> what the unpickler gets for it. numpy 1.x writes numpy.core.*, numpy 2.x
# numpy._core.*; the names of numpy's private extension module are accepted too (older pickles).
_STAND_INS: dict[tuple[str, str], object] = {("numpy", "ndarray"): _NDARRAY, ("numpy", "dtype"): _dtype,
                                             ("_codecs", "encode"): _codecs_encode,
                                             ("builtins", "bytes"): _bytes, ("builtins", "bytearray"): _bytearray}
for _pkg in ("numpy.core", "numpy._core"):
    for _mod in ("multiarray", "_multiarray_umath"):
        _STAND_INS[(f"{_pkg}.{_mod}", "_reconstruct")] = _reconstruct
        _STAND_INS[(f"{_pkg}.{_mod}", "scalar")] = _scalar
    _STAND_INS[(f"{_pkg}.numeric", "_frombuffer")] = _frombuffer
# numpy >= 1.25's dtype classes (numpy.dtypes.Float64DType, ...), for the plain kinds only.
for _t in (np.bool_, np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32, np.uint64, np.float16,
           np.float32, np.float64, np.longdouble, np.complex64, np.complex128, np.clongdouble, np.bytes_, np.str_,
           np.object_):
    _STAND_INS[("numpy.dtypes", type(np.dtype(_t)).__name__)] = _dtype
# Plain builtins whose construction from pickled values runs no code of the pickle's choosing.
_STAND_INS.update({("builtins", "set"): set, ("builtins", "frozenset"): frozenset,
                   ("builtins", "complex"): complex, ("builtins", "slice"): slice,
                   ("collections", "OrderedDict"): collections.OrderedDict})
ALLOWED_GLOBALS = frozenset(_STAND_INS)


# --------------------------------------------------------------------------- after the pickle


def _resolve(v):
    """A finished recipe's value (its array or dtype); anything else as it is."""
    if isinstance(v, _ArrayRecipe):
        if v.array is None:
            raise RefusedPickle("an array without its state")
        return v.array
    if isinstance(v, _DtypeRecipe):
        return _real_dtype(v)
    if isinstance(v, _Marker):
        raise RefusedPickle(f"a bare {v.name}")
    return v


def _finalize(root):
    """`root` with every recipe replaced by what it built. Lists, dicts and object arrays are
    fixed in place; tuples and slices (immutable) are rebuilt. Dict keys and set members cannot
    hold recipes (recipes are unhashable), so they are left alone."""
    # id of a container visited -> (the container, its replacement). The container is kept so that
    # its id cannot be reused by an object made later in the walk (a rebuilt tuple, say).
    seen: dict[int, tuple[object, object]] = {}
    in_progress: set[int] = set()

    def fix(v):
        v = _resolve(v)
        if isinstance(v, (str, bytes, bytearray, int, float, complex, type(None), np.generic)):
            return v
        if isinstance(v, np.ndarray) and v.dtype != object:
            return v
        key = id(v)
        if key in seen:
            return seen[key][1]
        if key in in_progress:
            if isinstance(v, (tuple, slice)):  # a tuple that contains itself (through a list): pickle-made only
                raise RefusedPickle("a tuple that contains itself")
            return v
        in_progress.add(key)
        if isinstance(v, list):
            seen[key] = (v, v)
            for i, x in enumerate(v):
                y = fix(x)
                if y is not x:
                    v[i] = y
        elif isinstance(v, dict):
            seen[key] = (v, v)
            if type(v) is not dict and vars(v):
                raise RefusedPickle(f"a {type(v).__name__} with attributes")
            for k, x in v.items():
                y = fix(x)
                if y is not x:
                    v[k] = y
        elif isinstance(v, np.ndarray):  # object array: built by _object_array, so C- or F-contiguous
            seen[key] = (v, v)
            flat = v.reshape(-1, order="A")
            for i in range(flat.size):
                x = flat[i]
                y = fix(x)
                if y is not x:
                    flat[i] = y
        elif isinstance(v, tuple):
            items = [fix(x) for x in v]
            seen[key] = (v, v if all(a is b for a, b in zip(items, v)) else tuple(items))
        elif isinstance(v, slice):
            seen[key] = (v, slice(fix(v.start), fix(v.stop), fix(v.step)))
        elif isinstance(v, (set, frozenset)):
            seen[key] = (v, v)
        else:  # defensive: every type the pickle can make is handled above
            raise RefusedPickle(f"an object of type {type(v).__name__}")
        in_progress.discard(key)
        return seen[key][1]

    return fix(root)


def _short(v) -> str:
    """repr() cut to a line's worth: the messages quote what a crafted file holds."""
    try:
        r = repr(v)
    except Exception:  # noqa: BLE001  (a repr of pickle-made objects is only for the message)
        r = f"<{type(v).__name__}>"
    return r if len(r) <= 80 else r[:77] + "..."


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that builds only plain numpy arrays, dtypes and scalars (by the rules of the
    module docstring) and plain builtins; `load()` returns the finished object."""

    def find_class(self, module: str, name: str):
        if module == "__builtin__":  # protocols 0-2 write Python 2's name of builtins
            module = "builtins"
        try:
            return _STAND_INS[(module, name)]
        except (KeyError, TypeError):
            raise UnsafePickle(str(module), str(name)) from None

    def persistent_load(self, pid):
        raise pickle.UnpicklingError("persistent ids are not allowed")

    def load(self):
        return _finalize(super().load())


def restricted_loads(data: bytes):
    """`pickle.loads` through `RestrictedUnpickler`."""
    return RestrictedUnpickler(io.BytesIO(data)).load()


def load_npy(path: str | Path) -> np.ndarray:
    """The array in a `.npy` file; object arrays are unpickled with `RestrictedUnpickler`
    (`np.save` of one dict gives a 0-d object array: `load_npy(path).item()` is the dict).

    Raises SourceError (naming the file, one line) for a missing, non-.npy, truncated, unsafe or
    inconsistent file.
    """
    from numpy.lib import format as npy_format

    path = Path(path)
    if path.is_dir():
        raise SourceError(path, "is a folder, not a .npy file")
    if not path.is_file():
        raise SourceError(path, "file not found")
    with open(path, "rb") as f:
        try:
            version = npy_format.read_magic(f)
        except ValueError as e:
            raise SourceError(path, f"not a NumPy .npy file ({e})") from None
        try:
            if version == (1, 0):
                shape, fortran, dtype = npy_format.read_array_header_1_0(f)
            else:
                shape, fortran, dtype = npy_format.read_array_header_2_0(f)
        except Exception as e:  # noqa: BLE001  (numpy's header parser raises ValueError, SyntaxError, TokenError, ...)
            raise SourceError(path, f"corrupt .npy header ({type(e).__name__}: {_one_line(e)})") from None
        data_bytes = os.fstat(f.fileno()).st_size - f.tell()
        if any(n < 0 for n in shape):
            raise SourceError(path, f"corrupt .npy header (shape {shape})")
        count = math.prod(shape)
        if not dtype.hasobject:
            # The header decides the allocation: check it against the file first.
            if count * dtype.itemsize != data_bytes or (dtype.itemsize == 0 and count > data_bytes):
                raise SourceError(path, f"the header announces {shape} of {dtype} ({count * dtype.itemsize} bytes) "
                                        f"but the file holds {data_bytes} bytes of data: truncated or corrupt")
            try:
                return np.load(path, allow_pickle=False)
            except (ValueError, EOFError, OSError) as e:
                raise SourceError(path, f"cannot read the array: {_one_line(e)}") from None
        if dtype != np.dtype(object):
            raise SourceError(path, f"header dtype {dtype}: structured dtypes holding objects are not read")
        # An object array: nothing is allocated from the header; the pickle's own list decides.
        try:
            arr = RestrictedUnpickler(f).load()
        except UnsafePickle as e:
            raise SourceError(path, f"refused to unpickle {e.module}.{e.name}: a data file may hold only numpy "
                                    "arrays and plain containers, and loading this one would call other code "
                                    "(nothing was run)") from None
        except RefusedPickle as e:
            raise SourceError(path, f"refused pickled data: {_one_line(e)} (nothing was built from it)") from None
        except RecursionError:
            raise SourceError(path, "pickled data nested too deeply") from None
        except Exception as e:  # noqa: BLE001  (whatever a damaged stream makes the unpickler raise)
            raise SourceError(path, f"truncated or corrupt pickled data ({type(e).__name__}: {_one_line(e)})") from None
    if not isinstance(arr, np.ndarray):
        raise SourceError(path, f"the pickled payload is a {type(arr).__name__}, not an array")
    if arr.dtype != object or arr.shape != tuple(shape):
        raise SourceError(path, f"the payload ({arr.dtype} {arr.shape}) differs from the header's "
                                f"(object {tuple(shape)})")
    return arr


def _one_line(e: BaseException) -> str:
    s = " ".join(str(e).split())
    return s if len(s) <= 300 else s[:297] + "..."
