"""The one wire codec (client/dexroam_client/codec.py): both array layouts round-trip, each is the
published format (openpi's `__ndarray__` maps, msgpack-numpy's `nd` maps, checked against the
msgpack-numpy package), and pickled / object / malformed payloads are refused."""

from __future__ import annotations

import msgpack
import msgpack_numpy
import numpy as np
import pytest

from dexroam_train.client.codec import CodecError, packb, unpackb

OBJ = {
    "f32": np.arange(6, dtype=np.float32).reshape(2, 3),
    "u8": np.zeros((4, 5, 3), dtype=np.uint8),
    "i64": np.array([-1, 2**40]),
    "bool": np.array([True, False]),
    "f32_scalar": np.float32(2.5),
    "i16_scalar": np.int16(-7),
    "empty": np.zeros((0, 56), dtype=np.float32),
    "nested": {"list": [1, "a", None], "tuple": (1, 2)},
    "noncontig": np.arange(12.0).reshape(3, 4)[:, ::2],
    "fortran": np.asfortranarray(np.arange(12.0).reshape(3, 4)),
    "datetime": np.array(["2026-01-01", "2026-06-30"], dtype="datetime64[D]"),
    "zero_d": np.array(3.5, dtype=np.float32),
}


@pytest.mark.parametrize("layout", ["openpi", "msgpack_numpy"])
def test_round_trip(layout):
    back = unpackb(packb(OBJ, layout=layout))
    for k in ("f32", "u8", "i64", "bool", "empty", "noncontig", "fortran", "datetime", "zero_d"):
        np.testing.assert_array_equal(back[k], OBJ[k])
        assert back[k].dtype == OBJ[k].dtype and back[k].flags.writeable
    assert back["f32_scalar"] == 2.5 and isinstance(back["f32_scalar"], np.float32)
    assert back["i16_scalar"] == -7 and isinstance(back["i16_scalar"], np.int16)
    assert back["nested"] == {"list": [1, "a", None], "tuple": [1, 2]}


def test_openpi_layout_is_openpis_map():
    raw = msgpack.unpackb(packb({"a": np.ones((2, 2), np.float32), "s": np.int32(3)}), raw=False)
    assert raw["a"] == {
        b"__ndarray__": True,
        b"data": np.ones((2, 2), np.float32).tobytes(),
        b"dtype": "<f4",
        b"shape": [2, 2],
    }
    assert raw["s"] == {b"__npgeneric__": True, b"data": 3, b"dtype": "<i4"}


def test_msgpack_numpy_layout_interoperates_with_the_package():
    theirs = msgpack.unpackb(
        packb(OBJ, layout="msgpack_numpy"), object_hook=msgpack_numpy.decode, raw=False
    )
    np.testing.assert_array_equal(theirs["f32"], OBJ["f32"])
    assert theirs["f32_scalar"] == 2.5
    ours = unpackb(
        msgpack.packb({"a": OBJ["u8"], "s": np.float64(1.5)}, default=msgpack_numpy.encode)
    )
    np.testing.assert_array_equal(ours["a"], OBJ["u8"])
    assert ours["s"] == 1.5


def test_refusals():
    with pytest.raises(CodecError, match="object"):
        packb({"x": np.array([{}], dtype=object)})
    with pytest.raises(CodecError, match="complex"):
        packb({"x": np.zeros(2, np.complex64)}, layout="msgpack_numpy")
    pickled = msgpack.packb(np.array([object()], dtype=object), default=msgpack_numpy.encode)
    with pytest.raises(CodecError, match="refusing numpy payload"):
        unpackb(pickled)
    short = msgpack.packb(
        {b"__ndarray__": True, b"data": b"\0" * 7, b"dtype": "<f4", b"shape": [2]}
    )
    with pytest.raises(CodecError, match="does not fit shape"):
        unpackb(short)
    openpi_object = msgpack.packb(
        {b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]}
    )
    with pytest.raises(CodecError, match="refusing"):
        unpackb(openpi_object)
    with pytest.raises(CodecError, match="not a valid msgpack message"):
        unpackb(b"\xc1")
    with pytest.raises(ValueError, match="layout must be one of"):
        packb({}, layout="pickle")


def test_npy_layout_of_gr00t_n15():
    """Isaac-GR00T N1.5's service: arrays as .npy file bytes; pickled .npy content is refused."""
    import io

    seen: set[str] = set()
    raw = packb({"a": OBJ["f32"], "s": np.float32(1.5)}, layout="npy")
    plain = msgpack.unpackb(raw)
    assert plain["a"]["__ndarray_class__"] is True and plain["s"] == 1.5
    np.testing.assert_array_equal(
        np.load(io.BytesIO(plain["a"]["as_npy"]), allow_pickle=False), OBJ["f32"]
    )
    back = unpackb(raw, seen)
    np.testing.assert_array_equal(back["a"], OBJ["f32"])
    assert seen == {"npy"}
    buffer = io.BytesIO()
    np.save(buffer, np.array([object()], dtype=object), allow_pickle=True)
    with pytest.raises(CodecError, match="not a plain .npy array"):
        unpackb(msgpack.packb({"x": {"__ndarray_class__": True, "as_npy": buffer.getvalue()}}))
