"""The fused BEV sampling kernel (csrc/bev_sample.cc), compiled on first use and loaded with ctypes.

The shared library is cached under $OMNID_CACHE (default ~/.cache/omnid), named by the source's
hash, so an edited kernel is rebuilt and concurrent first uses do not collide (each compiles to its
own temporary name and renames). No compiler, a failed compile or OMNID_BEV_KERNEL=0: available()
is False and omnid_train.bev falls back to grid_sample, with the same arithmetic.
"""
import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile

import torch

SOURCE = os.path.join(os.path.dirname(__file__), "csrc", "bev_sample.cc")
_lib = None
_tried = False


def _cache_dir() -> str:
    return os.environ.get("OMNID_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "omnid")


def _build() -> str:
    with open(SOURCE, "rb") as f:
        digest = hashlib.sha1(f.read()).hexdigest()[:12]
    out_dir = _cache_dir()
    try:
        os.makedirs(out_dir, exist_ok=True)
    except OSError:  # no writable home: this process's own folder
        out_dir = tempfile.mkdtemp(prefix="omnid-bev-")
    path = os.path.join(out_dir, f"bev_sample-{digest}.so")
    if not os.path.exists(path):
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
        os.close(fd)
        cmd = [os.environ.get("CXX", "c++"), "-O3", "-std=c++17", "-fopenmp", "-shared", "-fPIC", SOURCE, "-o", tmp]
        subprocess.run(cmd, check=True, capture_output=True)
        os.replace(tmp, path)
    return path


def _load():
    global _lib, _tried
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("OMNID_BEV_KERNEL", "1") == "0":
        return None
    try:
        lib = ctypes.CDLL(_build())
    except (OSError, subprocess.CalledProcessError) as e:
        err = getattr(e, "stderr", b"") or b""
        print(f"omnid_train: the fused BEV kernel is unavailable ({e} {err.decode(errors='replace')[:400]}); "
              "using grid_sample", file=sys.stderr)
        return None
    i64, p, i32 = ctypes.c_int64, ctypes.c_void_p, ctypes.c_int
    lib.omnid_bev_sample_forward.argtypes = [p, p, p, p] + [i64] * 8 + [i32]
    lib.omnid_bev_sample_backward.argtypes = [p] * 7 + [i64] * 8 + [i32]
    _lib = lib
    return lib


def disable() -> None:
    """Use grid_sample from now on in this process (a baseline, or a test of the fallback)."""
    global _lib, _tried
    _lib, _tried = None, True


def available() -> bool:
    return _load() is not None


def _ptr(t: torch.Tensor):
    assert t.is_contiguous() and t.dtype == torch.float32
    return ctypes.c_void_p(t.data_ptr())


def forward(table, loc, w, out, dims):
    _load().omnid_bev_sample_forward(_ptr(table), _ptr(loc), _ptr(w), _ptr(out), *dims, torch.get_num_threads())


def backward(table, loc, w, gout, gtable, gloc, gw, dims):
    _load().omnid_bev_sample_backward(_ptr(table), _ptr(loc), _ptr(w), _ptr(gout), _ptr(gtable), _ptr(gloc),
                                      _ptr(gw), *dims, torch.get_num_threads())
