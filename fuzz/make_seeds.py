#!/usr/bin/env python3
"""Seed corpora for the fuzz targets, from the test data: valid PredictRequests for each fuzzed
policy (raw, PNG and JPEG images, float, uint16 and PNG16 depth, camera poses, weights, samplers,
extra tensors), the repository's YAML files, and safetensors files of the shipped and test models.

  python3 fuzz/make_seeds.py OUT_DIR   (writes OUT_DIR/{request,config,safetensors}/)"""
from __future__ import annotations

import os
import pathlib
import sys

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "clients" / "python"))
sys.path.insert(0, os.environ.get("OMNID_PYTHON_DIR", str(REPO / "build" / "python")))
from omnid_client.client import _request, pb  # noqa: E402


def jpeg(req):
    """The request with every RGB image re-encoded as JPEG (Pillow, python3-pil)."""
    import io

    from PIL import Image

    for o in req.observations:
        for v in o.views.values():
            if v.HasField("rgb") and v.rgb.encoding == pb.IMAGE_ENCODING_RGB8:
                a = np.frombuffer(v.rgb.data, np.uint8).reshape(v.rgb.height, v.rgb.width, 3)
                buf = io.BytesIO()
                Image.fromarray(a).save(buf, format="JPEG", quality=80)
                v.rgb.encoding = pb.IMAGE_ENCODING_JPEG
                v.rgb.data = buf.getvalue()
    return req


def camera(rng, size=84, depth_enc=None):
    rgb = rng.integers(0, 255, size=(size, size, 3), dtype=np.uint8)
    depth = np.full((size, size), 0.8, np.float32) + rng.normal(0, 0.01, (size, size)).astype(np.float32)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 3] = [0.5, 0.0, 0.6]
    mask = (rng.integers(0, 3, size=(size, size)) * (rng.random((size, size)) < 0.1)).astype(np.uint8)
    return dict(rgb=rgb, depth=depth, mask=mask, intrinsics=[80, 80, size / 2 - 0.5, size / 2 - 0.5],
                extrinsics=pose.reshape(-1).tolist())


def requests():
    rng = np.random.default_rng(0)
    proprio = np.zeros(4, np.float32)
    yield "gab", _request("gab", [dict(proprio=proprio)] * 2, weights={"ga": 0.3, "gb": 0.7}, seed=1)
    yield "gab_sampler", _request("gab", [dict(proprio=proprio)] * 2, sampler={"kind": "ddim", "steps": 5},
                                  composition="linear")
    yield "gs", _request("gs", [dict(proprio=proprio)] * 2, sampler={"kind": "ddpm", "steps": 3})
    for enc in (None, "png", "jpeg"):
        name = enc or "raw"
        post = jpeg if enc == "jpeg" else (lambda r: r)
        enc = None if enc == "jpeg" else enc
        views = {"front": camera(rng)}
        yield f"gcam_{name}", post(_request("gcam", [dict(proprio=proprio, views=views)] * 2, image_encoding=enc,
                                       robot_id="r", episode_id="e"))
        yield f"health_{name}", post(_request("health", [dict(proprio=proprio, views=views)] * 2, image_encoding=enc,
                                         robot_id="r"))
        lift = {c: camera(rng) for c in ("front", "wrist", "side")}
        yield f"lift_{name}", post(_request("lift", [dict(proprio=proprio, views=lift)] * 2, image_encoding=enc))
        yield f"lift_gated_{name}", post(_request("lift_gated", [dict(proprio=proprio, views=lift)] * 2,
                                                  image_encoding=enc))
    yield "gv", _request("gv", [dict(proprio=proprio, extra={"v": np.zeros(3, np.float32)})] * 2)


def write(out: pathlib.Path) -> None:
    req = out / "request"
    cfg = out / "config"
    st = out / "safetensors"
    http = out / "http"
    for d in (req, cfg, st, http):
        d.mkdir(parents=True, exist_ok=True)
    n = 0
    for name, r in requests():
        (req / f"{name}.pb").write_bytes(r.SerializeToString())
        n += 1
    # fuzz_config: the first byte picks the loader (0 server, 1 policy, 2 experiment, 3 tokens).
    kinds = [(0, ["config/server.yaml"]), (1, ["tests/data/policies/*.yaml", "config/policies/*.yaml"]),
             (2, ["tests/data/experiments/*.yaml", "config/experiments/*.yaml"]),
             (3, ["tests/data/bad/*tokens*.yaml"])]
    m = 0
    for k, patterns in kinds:
        for pat in patterns:
            for f in sorted(REPO.glob(pat)):
                (cfg / f"{k}_{f.parent.name}_{f.name}").write_bytes(bytes([k]) + f.read_bytes())
                m += 1
    (cfg / "3_tokens.yaml").write_bytes(bytes([3]) + b"tokens:\n  - {name: r, sha256: "
                                        + b"a" * 64 + b", scopes: [predict], robot_prefix: arm-}\n")
    s = 0
    for f in sorted(REPO.glob("config/models/*/*.safetensors")):
        data = f.read_bytes()
        if len(data) <= 1 << 20:
            (st / f"{f.parent.name}.safetensors").write_bytes(data)
            s += 1
    # A small hand-made file too (F16, I64, metadata), and the header of a large one.
    (st / "tiny.safetensors").write_bytes(
        len(b'{"a":{"dtype":"F16","shape":[2],"data_offsets":[0,4]},"__metadata__":{"k":"v"}}').to_bytes(8, "little")
        + b'{"a":{"dtype":"F16","shape":[2],"data_offsets":[0,4]},"__metadata__":{"k":"v"}}' + b"\x00<\x00\xc0")
    # fuzz_http: request heads (without the blank line that ends them) of the metrics port.
    heads = [b"GET / HTTP/1.1\r\nHost: x", b"GET /metrics HTTP/1.1\r\nHost: x\r\nAccept: */*",
             b"HEAD /metrics HTTP/1.0", b"GET /status?robot=a%20b&x=1 HTTP/1.1\r\nAuthorization: Bearer t",
             b"GET /experiments/lift_blend HTTP/1.1\r\nContent-Length: 0", b"POST / HTTP/1.1\r\nContent-Length: 3"]
    for i, h in enumerate(heads):
        (http / f"head{i}.txt").write_bytes(h)
    print(f"make_seeds: {n} requests, {m + 1} config files, {s + 1} safetensors files in {out}")


if __name__ == "__main__":
    write(pathlib.Path(sys.argv[1]))
