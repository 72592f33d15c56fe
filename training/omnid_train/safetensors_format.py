"""The safetensors file format, read and written by this project's own code.

Layout: 8 bytes little-endian u64 N, then N bytes of UTF-8 JSON, then the data buffer. The JSON maps
each tensor name to {"dtype", "shape", "data_offsets": [begin, end]} (byte offsets into the data
buffer, which starts right after the header) and may hold "__metadata__": {str: str}. Tensors are
row-major, little-endian. The writer pads the header with spaces to a multiple of 8 bytes and lays
tensors out in name order without gaps; the reader accepts any layout the format allows.
"""
import json
import struct
from collections import OrderedDict
from typing import Dict, Mapping, Optional, Tuple

import numpy as np
import torch

_DTYPES = {
    "F64": np.dtype("<f8"), "F32": np.dtype("<f4"), "F16": np.dtype("<f2"),
    "I64": np.dtype("<i8"), "I32": np.dtype("<i4"), "I16": np.dtype("<i2"), "I8": np.dtype("i1"),
    "U64": np.dtype("<u8"), "U32": np.dtype("<u4"), "U16": np.dtype("<u2"), "U8": np.dtype("u1"),
    "BOOL": np.dtype("?"),
}
_NAMES = {v: k for k, v in _DTYPES.items()}
_MAX_HEADER = 100 * 1024 * 1024


def _to_numpy(t) -> np.ndarray:
    if torch.is_tensor(t):
        if t.dtype == torch.bfloat16:
            raise TypeError("BF16 is not written by omnid_train; convert to F32")
        t = t.detach().cpu().contiguous().numpy()
    a = np.asarray(t)
    if not a.flags.c_contiguous:
        a = a.copy(order="C")  # np.ascontiguousarray would turn a scalar into shape (1,)
    return a.astype(a.dtype.newbyteorder("<"), copy=False)


def save_file(tensors: Mapping[str, "torch.Tensor | np.ndarray"], path: str,
              metadata: Optional[Mapping[str, str]] = None) -> None:
    header: Dict[str, object] = {}
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    arrays = []
    offset = 0
    for name in sorted(tensors):
        if name == "__metadata__":
            raise ValueError("'__metadata__' is reserved")
        a = _to_numpy(tensors[name])
        dt = _NAMES.get(a.dtype)
        if dt is None:
            raise TypeError(f"{name}: unsupported dtype {a.dtype}")
        nbytes = a.nbytes
        header[name] = {"dtype": dt, "shape": list(a.shape), "data_offsets": [offset, offset + nbytes]}
        arrays.append(a)
        offset += nbytes
    blob = json.dumps(header, separators=(",", ":")).encode("utf-8")
    blob += b" " * (-(8 + len(blob)) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(blob)))
        f.write(blob)
        for a in arrays:
            f.write(a.tobytes(order="C"))


def read_header(buf: bytes) -> Tuple[dict, int]:
    """Returns (header dict, start of the data buffer); checks the offsets."""
    if len(buf) < 8:
        raise ValueError("safetensors: file shorter than 8 bytes")
    (n,) = struct.unpack("<Q", buf[:8])
    if n > _MAX_HEADER or 8 + n > len(buf):
        raise ValueError(f"safetensors: header length {n} exceeds file size {len(buf)}")
    header = json.loads(buf[8:8 + n].decode("utf-8"))
    if not isinstance(header, dict):
        raise ValueError("safetensors: header is not a JSON object")
    start = 8 + n
    data_len = len(buf) - start
    spans = []
    for name, info in header.items():
        if name == "__metadata__":
            continue
        dt = _DTYPES.get(info.get("dtype"))
        if dt is None:
            raise ValueError(f"safetensors: {name}: unsupported dtype {info.get('dtype')!r}")
        b, e = info["data_offsets"]
        count = int(np.prod(info["shape"], dtype=np.int64))
        if not (0 <= b <= e <= data_len) or e - b != count * dt.itemsize:
            raise ValueError(f"safetensors: {name}: data_offsets {b},{e} do not fit shape "
                             f"{info['shape']} {info['dtype']} in a {data_len}-byte buffer")
        spans.append((b, e, name))
    spans.sort()
    for (b0, e0, n0), (b1, e1, n1) in zip(spans, spans[1:]):
        if b1 < e0:
            raise ValueError(f"safetensors: {n0} and {n1} overlap")
    return header, start


def load_file(path: str) -> "OrderedDict[str, torch.Tensor]":
    tensors, _ = load_file_with_metadata(path)
    return tensors


def load_file_with_metadata(path: str):
    with open(path, "rb") as f:
        buf = f.read()
    header, start = read_header(buf)
    out = OrderedDict()
    for name in sorted(k for k in header if k != "__metadata__"):
        info = header[name]
        b, e = info["data_offsets"]
        a = np.frombuffer(buf, dtype=_DTYPES[info["dtype"]], count=(e - b) // _DTYPES[info["dtype"]].itemsize,
                          offset=start + b).reshape(info["shape"])
        out[name] = torch.from_numpy(a.astype(a.dtype.newbyteorder("="), copy=True))
    return out, dict(header.get("__metadata__", {}))
