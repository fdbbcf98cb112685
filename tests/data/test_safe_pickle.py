import collections
import os
import pickle

import numpy as np
import pytest

from gendrive.data.safe_pickle import first_opcode, pickles_a_dict, safe_load


def test_plain_containers_and_numpy_arrays_load():
    obj = {
        "a": np.arange(4, dtype=np.float32),
        "b": [1, 2.5, "x"],
        "c": collections.defaultdict(int, k=1),
        "d": np.float64(2.0),
    }
    back = safe_load(pickle.dumps(obj))
    np.testing.assert_array_equal(back["a"], obj["a"])
    assert back["b"] == obj["b"] and back["c"]["k"] == 1 and back["d"] == 2.0


@pytest.mark.parametrize("payload", [os.system, eval, pickle.loads])
def test_code_execution_globals_are_refused(payload):
    with pytest.raises(pickle.UnpicklingError, match="refused to load global"):
        safe_load(pickle.dumps(payload))


def test_reduce_based_exploit_is_refused():
    class Exploit:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    with pytest.raises(pickle.UnpicklingError, match="refused"):
        safe_load(pickle.dumps(Exploit()))


def test_protocol_5_arrays_load():
    # OpenScene pickles with pickle.HIGHEST_PROTOCOL: numpy rebuilds arrays through numeric._frombuffer
    obj = [{"gt_boxes": np.arange(14.0).reshape(2, 7), "gt_names": np.array(["vehicle", "pedestrian"])}]
    back = safe_load(pickle.dumps(obj, protocol=5))
    np.testing.assert_array_equal(back[0]["gt_boxes"], obj[0]["gt_boxes"])
    assert back[0]["gt_names"].tolist() == ["vehicle", "pedestrian"]


def test_frombuffer_cannot_make_object_arrays():
    class ObjectBuffer:
        def __reduce__(self):
            return (np._core.numeric._frombuffer, (b"\x00" * 8, np.dtype("O"), (1,), "C"))

    with pytest.raises(ValueError, match="OBJECT"):
        safe_load(pickle.dumps(ObjectBuffer(), protocol=5))


@pytest.mark.parametrize("protocol", range(1, pickle.HIGHEST_PROTOCOL + 1))
def test_the_top_level_object_is_told_from_the_first_bytes(protocol):
    assert pickles_a_dict(pickle.dumps({"a": np.zeros(3)}, protocol=protocol)[:16])
    assert first_opcode(pickle.dumps([1, 2], protocol=protocol)[:16])[0] == "EMPTY_LIST"
    assert not pickles_a_dict(pickle.dumps([{"a": 1}], protocol=protocol)[:16])
    assert not pickles_a_dict(pickle.dumps(collections.OrderedDict(a=1), protocol=protocol)[:64])  # not a dict op


def test_bytes_that_are_no_pickle_have_no_first_opcode():
    assert first_opcode(b"") is None and first_opcode(b"\xff\xfe garbage") is None and first_opcode(b"\x80") is None
    assert not pickles_a_dict(b'{"json": 1}')
