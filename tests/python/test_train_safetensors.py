"""The project's safetensors reader and writer follow the format's specification."""
import json
import os
import struct
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "training"))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from omnid_train.safetensors_format import load_file, load_file_with_metadata, save_file  # noqa: E402


def test_round_trip_keeps_names_dtypes_shapes_values_and_metadata(tmp_path):
    tensors = {"b.weight": torch.randn(3, 5), "a.bias": torch.arange(7, dtype=torch.float32),
               "scalar": torch.tensor(2.5), "empty": torch.zeros(0, 4), "ids": torch.arange(6, dtype=torch.int64),
               "mask": torch.tensor([True, False]), "half": torch.randn(4).half()}
    path = tmp_path / "w.safetensors"
    save_file(tensors, str(path), metadata={"format": "test", "n": 3})
    got, meta = load_file_with_metadata(str(path))
    assert list(got) == sorted(tensors)
    for k, v in tensors.items():
        assert got[k].dtype == v.dtype and got[k].shape == v.shape
        assert torch.equal(got[k], v)
    assert meta == {"format": "test", "n": "3"}


def test_written_layout_is_the_specified_one(tmp_path):
    path = tmp_path / "w.safetensors"
    save_file({"x": torch.tensor([1.0, -2.0]), "w": torch.ones(2, 2)}, str(path))
    buf = path.read_bytes()
    (n,) = struct.unpack("<Q", buf[:8])
    assert (8 + n) % 8 == 0
    header = json.loads(buf[8:8 + n])
    assert header["w"] == {"dtype": "F32", "shape": [2, 2], "data_offsets": [0, 16]}
    assert header["x"] == {"dtype": "F32", "shape": [2], "data_offsets": [16, 24]}
    assert np.frombuffer(buf[8 + n + 16:8 + n + 24], "<f4").tolist() == [1.0, -2.0]
    assert len(buf) == 8 + n + 24


def hand_written_file(path, header_extra=None, pad=True):
    """A file built from the spec alone: tensors in reverse name order, compact header, no padding."""
    a = np.array([[1, 2, 3], [4, 5, 6]], dtype="<f4")
    b = np.array([7, 8], dtype="<i4")
    data = b.tobytes() + a.tobytes()
    header = {"__metadata__": {"who": "someone else"},
              "alpha": {"dtype": "F32", "shape": [2, 3], "data_offsets": [8, 32]},
              "beta": {"dtype": "I32", "shape": [2], "data_offsets": [0, 8]}}
    header.update(header_extra or {})
    blob = json.dumps(header).encode()
    if pad:
        blob += b" " * (-len(blob) % 8)
    path.write_bytes(struct.pack("<Q", len(blob)) + blob + data)
    return a, b


@pytest.mark.parametrize("pad", [True, False])
def test_a_spec_conforming_file_from_elsewhere_loads(tmp_path, pad):
    path = tmp_path / "other.safetensors"
    a, b = hand_written_file(path, pad=pad)
    got, meta = load_file_with_metadata(str(path))
    assert got["alpha"].numpy().tolist() == a.tolist()
    assert got["beta"].dtype == torch.int32 and got["beta"].tolist() == [7, 8]
    assert meta == {"who": "someone else"}


def test_offsets_that_do_not_match_the_shape_are_refused(tmp_path):
    path = tmp_path / "bad.safetensors"
    hand_written_file(path, {"alpha": {"dtype": "F32", "shape": [3, 3], "data_offsets": [8, 32]}})
    with pytest.raises(ValueError, match="alpha"):
        load_file(str(path))


def test_overlapping_tensors_are_refused(tmp_path):
    path = tmp_path / "bad.safetensors"
    hand_written_file(path, {"beta": {"dtype": "I32", "shape": [2], "data_offsets": [8, 16]}})
    with pytest.raises(ValueError, match="overlap"):
        load_file(str(path))


def test_header_longer_than_the_file_is_refused(tmp_path):
    path = tmp_path / "bad.safetensors"
    path.write_bytes(struct.pack("<Q", 1000) + b"{}")
    with pytest.raises(ValueError, match="header length"):
        load_file(str(path))
