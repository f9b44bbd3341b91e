"""The wire format: arrays travel explicitly and come back equal; nothing but numeric arrays is
accepted; any bytes either decode to a map or raise WireError (never another error, never pickle)."""

import subprocess
import sys

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sahorizon.serving.protocol import RequestError, parse_infer
from sahorizon.serving.wire import WireError, pack, unpack


@pytest.mark.parametrize("dtype", ["float32", "float64", ">f8", "int64", "uint8", "bool", "int16"])
def test_arrays_round_trip_with_dtype_and_shape(dtype):
    a = (np.arange(24) % 3).astype(dtype).reshape(2, 3, 4)
    out = unpack(pack({"a": a, "nested": {"b": [a[0], 1.5, None, "s", b"raw"]}}))
    assert out["a"].shape == (2, 3, 4) and np.array_equal(out["a"], a) and out["a"].dtype == a.dtype.newbyteorder("<")
    assert not out["a"].flags.writeable
    assert out["nested"]["b"][1:] == [1.5, None, "s", b"raw"] and np.array_equal(out["nested"]["b"][0], a[0])


def test_only_numeric_arrays_are_sent_or_accepted():
    with pytest.raises(WireError, match="dtype object"):
        pack({"x": np.array([{}], dtype=object)})
    with pytest.raises(WireError, match="dtype"):
        pack({"x": np.zeros(2, dtype=[("a", "f4")])})
    for tag, match in (({"dtype": "|O", "shape": [1], "data": b"\0" * 8}, "refusing"),
                       ({"dtype": "<U2", "shape": [1], "data": b"\0" * 8}, "refusing"),
                       ({"dtype": "nonsense", "shape": [1], "data": b""}, "unknown array dtype"),
                       ({"dtype": "<f4", "shape": [3], "data": b"\0" * 4}, "needs 12 bytes"),
                       ({"dtype": "<f4", "shape": [-1], "data": b""}, "bad array shape"),
                       ({"dtype": "<f4", "shape": "3", "data": b""}, "needs a dtype string")):
        with pytest.raises(WireError, match=match):
            unpack(msgpack.packb({"x": {"__ndarray__": True, **tag}}, use_bin_type=True))


def test_bad_messages_raise_wire_error():
    for data, match in ((b"\xc1", "not a msgpack"), (msgpack.packb([1, 2]), "must be a map"),
                        (msgpack.packb({1: 2}), "not a msgpack"), ("text", "text frame"),
                        (msgpack.packb({"a": 1}) + b"\x01", "not a msgpack")):
        with pytest.raises(WireError, match=match):
            unpack(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_any_bytes_decode_to_a_map_or_raise_wire_error(data):
    try:
        assert isinstance(unpack(data), dict)
    except WireError:
        pass


SHAPES = {"robot0_eef_pos": (2, 3), "object": (2, 10)}


def _request(**changes):
    message = {"type": "infer", "id": 3, "obs": {k: np.zeros(s, np.float32) for k, s in SHAPES.items()}}
    message.update(changes)
    return message


def test_requests_are_checked_naming_what_is_wrong():
    ok = parse_infer(_request(obs={**_request()["obs"], "extra_camera": np.zeros(5)}), SHAPES, 7, 8)
    assert set(ok.obs) == set(SHAPES) and ok.obs["object"].dtype == np.float32 and ok.id == 3
    bad = {
        "unknown message type 'reset'": _request(type="reset"),
        "unknown request keys \\['bogus'\\]": _request(bogus=1),
        "lacks \\['object'\\]": _request(obs={"robot0_eef_pos": np.zeros((2, 3))}),
        "obs\\['object'\\] must have shape \\[2, 10\\], got \\[10\\]": _request(obs={**_request()["obs"], "object": np.zeros(10)}),
        "must be a float array, got dtype bool": _request(obs={**_request()["obs"], "object": np.zeros((2, 10), bool)}),
        "holds NaN or inf": _request(obs={**_request()["obs"], "object": np.full((2, 10), np.inf)}),
        "must be an array, got list": _request(obs={**_request()["obs"], "object": [[0.0] * 10] * 2}),
        "'seed' must be an int": _request(seed=-1),
        "'generator' must be a uint8 array": _request(generator=np.zeros(10, np.uint8)),
        "'prefix' must be an array": _request(prefix=np.zeros((8, 7))),
        "'prefix_until' must be a number": _request(prefix=np.zeros((2, 7)), prefix_until=0),
        "'id' must be an int or a string": _request(id=[1]),
    }
    for match, message in bad.items():
        with pytest.raises(RequestError, match=match):
            parse_infer(message, SHAPES, 7, 8)


def test_the_client_modules_import_neither_torch_nor_robosuite():
    code = ("import sys; import sahorizon.serving.client, sahorizon.serving.wire, sahorizon.serving.protocol; "
            "print(sorted(m for m in ('torch', 'robosuite', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
