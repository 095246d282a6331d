"""The wire codec of the policy servers and their clients: msgpack with numpy arrays.

Two array layouts are in use by the clients these servers speak to, and both are written here
from their published formats:

- ``"openpi"`` (openpi's ``openpi_client.msgpack_numpy``): an array is the map
  ``{b"__ndarray__": True, b"data": raw C-order bytes, b"dtype": dtype.str, b"shape": [...]}``,
  a numpy scalar ``{b"__npgeneric__": True, b"data": <native value>, b"dtype": dtype.str}``.
- ``"msgpack_numpy"`` (the `msgpack-numpy` package, which Isaac-GR00T's ZMQ service uses): an
  array is ``{b"nd": True, b"type": dtype.str, b"kind": b"", b"shape": [...], b"data": bytes}``,
  a scalar ``{b"nd": False, b"type": dtype.str, b"kind": b"", b"data": bytes}``.
- ``"npy"`` (the inference service of Isaac-GR00T N1.5, ``gr00t/eval/service.py``): an array is
  ``{"__ndarray_class__": True, "as_npy": <the .npy file bytes, np.save(allow_pickle=False)>}``;
  numpy scalars go as plain msgpack values.

`unpackb` reads all three (`seen` collects which ones a message used). Object, structured and complex dtypes are refused in both directions: the
msgpack-numpy package would pickle object arrays, and nothing read from a network may be
unpickled. Decoded arrays are writable copies (a policy may normalize them in place).

Only numpy and msgpack: this module is shared by the light client and the servers.
"""

from __future__ import annotations

import io
from typing import Any, Literal

import msgpack
import numpy as np

ArrayLayout = Literal["openpi", "msgpack_numpy", "npy"]
ARRAY_LAYOUTS = ("openpi", "msgpack_numpy", "npy")
_REFUSED_KINDS = ("O", "V", "c")  # object, structured/void, complex


class CodecError(ValueError):
    """A message that is not valid msgpack, or an array payload this codec refuses."""


def _check_dtype(dtype: np.dtype) -> np.dtype:
    if dtype.kind in _REFUSED_KINDS:
        raise CodecError(f"refusing numpy payload of dtype {dtype} (object/structured/complex)")
    return dtype


def _c_order(obj: np.ndarray) -> np.ndarray:
    # not np.ascontiguousarray: it turns a 0-d array into shape (1,)
    return obj if obj.flags.c_contiguous else obj.copy(order="C")


def _raw(arr: np.ndarray) -> Any:
    """The C-order bytes of `arr` for msgpack, without a copy where numpy can lend its buffer
    (a `memoryview` packs as bin, like bytes; `tobytes` would copy a 1 MB image once more)."""
    try:
        return memoryview(arr.reshape(-1)).cast("B")
    except (TypeError, ValueError):  # dtypes without a buffer format (datetime64, ...)
        return arr.tobytes()


def _encode_openpi(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        _check_dtype(obj.dtype)
        arr = _c_order(obj)
        return {
            b"__ndarray__": True,
            b"data": _raw(arr),
            b"dtype": arr.dtype.str,
            b"shape": list(arr.shape),
        }
    if isinstance(obj, np.generic):
        _check_dtype(obj.dtype)
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot serialize object of type {type(obj).__name__}")


def _encode_msgpack_numpy(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        _check_dtype(obj.dtype)
        arr = _c_order(obj)
        return {
            b"nd": True,
            b"type": arr.dtype.str,
            b"kind": b"",
            b"shape": list(arr.shape),
            b"data": _raw(arr),
        }
    if isinstance(obj, np.generic):
        _check_dtype(obj.dtype)
        return {b"nd": False, b"type": obj.dtype.str, b"kind": b"", b"data": obj.tobytes()}
    raise TypeError(f"cannot serialize object of type {type(obj).__name__}")


def _encode_npy(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        _check_dtype(obj.dtype)
        buffer = io.BytesIO()
        np.save(buffer, obj, allow_pickle=False)
        return {"__ndarray_class__": True, "as_npy": buffer.getvalue()}
    if isinstance(obj, np.generic):
        _check_dtype(obj.dtype)
        return obj.item()
    raise TypeError(f"cannot serialize object of type {type(obj).__name__}")


_ENCODERS = {"openpi": _encode_openpi, "msgpack_numpy": _encode_msgpack_numpy, "npy": _encode_npy}


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _array(data: Any, dtype_str: Any, shape: Any) -> np.ndarray:
    dtype = _check_dtype(np.dtype(_text(dtype_str)))
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise CodecError(f"array payload must be bytes, got {type(data).__name__}")
    shape = tuple(int(s) for s in shape)
    if any(s < 0 for s in shape) or len(data) != int(np.prod(shape)) * dtype.itemsize:
        raise CodecError(f"array payload of {len(data)} bytes does not fit shape {shape} {dtype}")
    return np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def _npy(data: Any) -> np.ndarray:
    if not isinstance(data, (bytes, bytearray)):
        raise CodecError(f"'as_npy' must be bytes, got {type(data).__name__}")
    try:  # allow_pickle=False: an object array in the .npy bytes is refused, never unpickled
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as e:
        raise CodecError(f"refusing numpy payload: not a plain .npy array ({e})") from e
    _check_dtype(arr.dtype)
    return arr


def _decode(obj: dict, seen: set[str] | None = None) -> Any:
    try:
        if b"__ndarray__" in obj:
            _note(seen, "openpi")
            return _array(obj[b"data"], obj[b"dtype"], obj[b"shape"])
        if b"__npgeneric__" in obj:
            _note(seen, "openpi")
            dtype = _check_dtype(np.dtype(_text(obj[b"dtype"])))
            return dtype.type(obj[b"data"])
        if "__ndarray_class__" in obj or b"__ndarray_class__" in obj:
            _note(seen, "npy")
            return _npy(obj.get("as_npy", obj.get(b"as_npy")))
        if b"nd" in obj:
            _note(seen, "msgpack_numpy")
            kind = obj.get(b"kind", b"")
            if kind not in (b"", ""):
                raise CodecError(f"refusing numpy payload of kind {kind!r} (pickled object data)")
            if obj[b"nd"] is True:
                return _array(obj[b"data"], obj[b"type"], obj[b"shape"])
            dtype = _check_dtype(np.dtype(_text(obj[b"type"])))
            return np.frombuffer(obj[b"data"], dtype=dtype)[0]
    except CodecError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise CodecError(f"malformed numpy payload: {type(e).__name__}: {e}") from e
    return obj


def _note(seen: set[str] | None, layout: str) -> None:
    if seen is not None:
        seen.add(layout)


def packb(obj: Any, layout: ArrayLayout = "openpi") -> bytes:
    """msgpack bytes; numpy arrays/scalars in `layout` ("openpi", "msgpack_numpy" or "npy")."""
    if layout not in _ENCODERS:
        raise ValueError(f"layout must be one of {ARRAY_LAYOUTS}, got {layout!r}")
    return msgpack.packb(obj, default=_ENCODERS[layout], use_bin_type=True)


def unpackb(data: bytes, seen: set[str] | None = None) -> Any:
    """Inverse of `packb` for any layout; str keys stay str. Raises `CodecError`. The array
    layouts the message used are added to `seen` (a server answers in the client's layout)."""
    hook = _decode if seen is None else (lambda obj: _decode(obj, seen))
    try:
        return msgpack.unpackb(data, object_hook=hook, raw=False)
    except CodecError:
        raise
    except Exception as e:  # msgpack's own errors (ExtraData, FormatError, ...) and bad UTF-8
        raise CodecError(f"not a valid msgpack message: {type(e).__name__}: {e}") from e
