"""PolicyClient: a thin, typed wrapper over omnid.v1.PolicyService and grpc.health.v1."""
from __future__ import annotations

import dataclasses
import os
import queue
import struct
import threading
import time
import zlib
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

import grpc
import numpy as np
from google.protobuf import json_format

from omnid.v1 import policy_pb2 as pb
from omnid.v1 import policy_pb2_grpc as pb_grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

_COMPOSITION = {
    None: pb.COMPOSITION_MODE_UNSPECIFIED,
    "convex": pb.COMPOSITION_MODE_CONVEX,
    "linear": pb.COMPOSITION_MODE_LINEAR,
    "l2": pb.COMPOSITION_MODE_L2,
}


def encode_png(image: np.ndarray) -> bytes:
    """Encodes an HxWx3 uint8 RGB, an HxW uint8 (mask labels) or an HxW uint16 image as PNG
    (pure Python, zlib)."""
    a = np.ascontiguousarray(image)
    if a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        color, depth, rows = 2, 8, a.reshape(a.shape[0], -1)
    elif a.dtype == np.uint8 and a.ndim == 2:
        color, depth, rows = 0, 8, a
    elif a.dtype == np.uint16 and a.ndim == 2:
        color, depth, rows = 0, 16, a.astype(">u2").view(np.uint8).reshape(a.shape[0], -1)
    else:
        raise ValueError("encode_png takes HxWx3 uint8, HxW uint8 or HxW uint16, got %s %s" % (a.dtype, a.shape))
    raw = b"".join(b"\x00" + rows[i].tobytes() for i in range(rows.shape[0]))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    header = struct.pack(">IIBBBBB", a.shape[1], a.shape[0], depth, color, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def _image(rgb: Any, encoding: Optional[str]) -> pb.Image:
    if isinstance(rgb, (bytes, bytearray)):
        kind = pb.IMAGE_ENCODING_PNG if bytes(rgb[:4]) == b"\x89PNG" else pb.IMAGE_ENCODING_JPEG
        return pb.Image(encoding=kind, data=bytes(rgb))
    a = np.ascontiguousarray(rgb, dtype=np.uint8)
    if a.ndim != 3 or a.shape[2] != 3:
        raise ValueError("rgb must be HxWx3 uint8, got shape %s" % (a.shape,))
    if encoding == "png":
        return pb.Image(encoding=pb.IMAGE_ENCODING_PNG, width=a.shape[1], height=a.shape[0], data=encode_png(a))
    return pb.Image(encoding=pb.IMAGE_ENCODING_RGB8, width=a.shape[1], height=a.shape[0], data=a.tobytes())


def _depth(depth: Any, encoding: Optional[str]) -> pb.DepthImage:
    if isinstance(depth, (bytes, bytearray)):
        return pb.DepthImage(encoding=pb.DEPTH_ENCODING_PNG16_MM, data=bytes(depth))
    a = np.ascontiguousarray(depth)
    if a.ndim != 2:
        raise ValueError("depth must be HxW, got shape %s" % (a.shape,))
    if a.dtype == np.uint16:
        if encoding == "png":
            return pb.DepthImage(encoding=pb.DEPTH_ENCODING_PNG16_MM, width=a.shape[1], height=a.shape[0], data=encode_png(a))
        return pb.DepthImage(encoding=pb.DEPTH_ENCODING_UINT16_MM, width=a.shape[1], height=a.shape[0], data=a.astype("<u2").tobytes())
    a = a.astype("<f4")
    if encoding == "png":
        mm = np.clip(np.nan_to_num(a) * 1000.0 + 0.5, 0, 65535).astype(np.uint16)
        return pb.DepthImage(encoding=pb.DEPTH_ENCODING_PNG16_MM, width=a.shape[1], height=a.shape[0], data=encode_png(mm))
    return pb.DepthImage(encoding=pb.DEPTH_ENCODING_FLOAT32_M, width=a.shape[1], height=a.shape[0], data=a.tobytes())


def _mask(mask: Any, encoding: Optional[str]) -> pb.MaskImage:
    if isinstance(mask, (bytes, bytearray)):
        return pb.MaskImage(encoding=pb.MASK_ENCODING_PNG, data=bytes(mask))
    a = np.ascontiguousarray(mask)
    if a.ndim != 2 or a.dtype != np.uint8:
        raise ValueError("mask must be HxW uint8 labels, got %s %s" % (a.dtype, a.shape))
    if encoding == "png":
        return pb.MaskImage(encoding=pb.MASK_ENCODING_PNG, width=a.shape[1], height=a.shape[0], data=encode_png(a))
    return pb.MaskImage(encoding=pb.MASK_ENCODING_LABEL8, width=a.shape[1], height=a.shape[0], data=a.tobytes())


def make_observation(obs: Any, image_encoding: Optional[str] = None) -> pb.Observation:
    """Builds a pb.Observation from a dict: proprio, views {name: {rgb, depth, mask, intrinsics,
    extrinsics}}, extra {name: array}, timestamp. A pb.Observation passes through. A mask is HxW
    uint8 labels (0 background, k the k-th task object) or PNG bytes."""
    if isinstance(obs, pb.Observation):
        return obs
    o = pb.Observation()
    if obs.get("proprio") is not None:
        o.proprio.extend(np.asarray(obs["proprio"], dtype=np.float32).ravel().tolist())
    for name, view in (obs.get("views") or {}).items():
        v = o.views[name]
        if view.get("rgb") is not None:
            v.rgb.CopyFrom(_image(view["rgb"], image_encoding))
        if view.get("depth") is not None:
            v.depth.CopyFrom(_depth(view["depth"], image_encoding))
        if view.get("mask") is not None:
            v.mask.CopyFrom(_mask(view["mask"], image_encoding))
        if view.get("intrinsics") is not None:
            fx, fy, cx, cy = [float(x) for x in np.asarray(view["intrinsics"]).ravel()[:4]]
            v.intrinsics.CopyFrom(pb.Intrinsics(fx=fx, fy=fy, cx=cx, cy=cy))
        if view.get("extrinsics") is not None:
            v.extrinsics.extend(np.asarray(view["extrinsics"], dtype=np.float32).ravel().tolist())
    for name, t in (obs.get("extra") or {}).items():
        a = np.asarray(t, dtype=np.float32)
        o.extra[name].shape.extend(a.shape)
        o.extra[name].values.extend(a.ravel().tolist())
    if obs.get("timestamp") is not None:
        o.timestamp = float(obs["timestamp"])
    return o


@dataclasses.dataclass
class PredictResult:
    actions: np.ndarray  # (horizon, action_dim), robot units
    n_action_steps: int
    dt: float
    applied_weights: Dict[str, float]
    skipped_experts: List[str]
    experiment: str
    arm: str
    timings: Dict[str, int]  # microseconds: queue, preprocess, encode, denoise, total
    seed: int
    weight_source: str
    skipped: Dict[str, str] = dataclasses.field(default_factory=dict)  # expert -> why it was dropped
    real_time: Dict[str, Any] = dataclasses.field(default_factory=dict)  # method, prefix_steps, prefix_error
    raw: Any = dataclasses.field(repr=False, default=None)

    @staticmethod
    def from_proto(r: pb.PredictResponse) -> "PredictResult":
        actions = np.asarray(r.actions, dtype=np.float32).reshape(r.horizon, r.action_dim)
        t = r.timings
        return PredictResult(
            actions=actions, n_action_steps=r.n_action_steps, dt=r.dt,
            applied_weights=dict(r.applied_weights), skipped_experts=list(r.skipped_experts),
            experiment=r.experiment, arm=r.arm,
            timings=dict(queue=t.queue_us, preprocess=t.preprocess_us, encode=t.encode_us,
                         denoise=t.denoise_us, total=t.total_us),
            seed=r.seed, weight_source=r.weight_source,
            skipped={k.name: k.reason for k in r.skipped},
            real_time=dict(method=r.real_time_method, prefix_steps=r.real_time_prefix_steps,
                           prefix_error=r.real_time_prefix_error) if r.real_time_method else {},
            raw=r)


def _request(policy: str, observations: Iterable[Any], weights=None, profile=None, sampler=None,
             seed=None, robot_id="", episode_id="", composition=None, experiment="", priority=0,
             image_encoding=None, real_time=None) -> pb.PredictRequest:
    req = pb.PredictRequest(policy=policy, robot_id=robot_id or "", episode_id=episode_id or "",
                            profile=profile or "", experiment=experiment or "", priority=int(priority))
    if isinstance(observations, (dict, pb.Observation)):
        observations = [observations]
    for o in observations:
        req.observations.append(make_observation(o, image_encoding))
    for k, v in (weights or {}).items():
        req.weights[k] = float(v)
    if sampler:
        req.sampler.CopyFrom(pb.Sampler(kind=sampler.get("kind", ""), steps=int(sampler.get("steps", 0)),
                                        eta=float(sampler.get("eta", 0.0)),
                                        sigmas=[float(v) for v in sampler.get("sigmas", [])],
                                        method=sampler.get("method", ""),
                                        candidates=int(sampler.get("candidates", 0))))
    if real_time is not None:
        req.real_time.CopyFrom(_real_time(real_time))
    if seed is not None:
        req.seed = int(seed)
    if composition not in _COMPOSITION:
        raise ValueError("composition must be convex, linear or l2, got %r" % (composition,))
    req.composition = _COMPOSITION[composition]
    return req


def _real_time(rt: Mapping[str, Any]) -> pb.RealTime:
    """real_time=dict(prefix=(K, action_dim) array in robot units, delay=D, method="rtc"|"inpaint"|
    "bid", schedule="exp"|"linear"|"hard", mask_horizon=E, beta_max=b); in a session the prefix
    may be left out and executed=steps given instead (the server keeps the chunk it sent last)."""
    unknown = set(rt) - {"prefix", "delay", "executed", "method", "schedule", "mask_horizon", "beta_max"}
    if unknown:
        raise ValueError("real_time: unknown keys %s" % sorted(unknown))
    out = pb.RealTime(delay=int(rt.get("delay", 0)), executed=int(rt.get("executed", 0)),
                      method=rt.get("method", ""), schedule=rt.get("schedule", ""),
                      mask_horizon=int(rt.get("mask_horizon", 0)), beta_max=float(rt.get("beta_max", 0.0)))
    if rt.get("prefix") is not None:
        out.prefix.extend(float(v) for v in np.asarray(rt["prefix"], dtype=np.float32).ravel())
    return out


class Session:
    """One robot's StreamPredict session; the server keeps its observation history.

    The client keeps the last n_obs_steps observations too, so a session whose replica goes away
    (UNAVAILABLE: a fleet behind a load balancer) is reopened, reaching another replica, and the
    history re-sent, for up to `reconnect_s` seconds."""

    def __init__(self, client: "PolicyClient", policy: str, robot_id: str, episode_id: str,
                 timeout: Optional[float], defaults: Mapping[str, Any], reconnect_s: float = 5.0,
                 history: int = 16):
        self._client, self._policy, self._robot_id, self.episode_id = client, policy, robot_id, episode_id
        self._defaults = dict(defaults)
        self._timeout, self.reconnect_s, self._history_len = timeout, reconnect_s, history
        self._history: List[pb.Observation] = []
        self._lock = threading.Lock()
        self.reconnects = 0
        self._open()

    def _open(self) -> None:
        self._requests: "queue.Queue[Optional[pb.PredictRequest]]" = queue.Queue()
        self._call = self._client.stub.StreamPredict(iter(self._requests.get, None), timeout=self._timeout,
                                                     metadata=self._client._metadata(self._robot_id))
        self._unanswered = 0  # observe() calls whose answers are still to be read

    def _session_request(self, observation: Any, kwargs) -> pb.PredictRequest:
        args = dict(self._defaults)
        args.update(kwargs)
        episode_id = args.pop("episode_id", self.episode_id)
        if episode_id != self.episode_id:
            self._history = []
        self.episode_id = episode_id
        req = _request(self._policy, observation, robot_id=self._robot_id, episode_id=episode_id, **args)
        self._history = (self._history + list(req.observations))[-self._history_len:]
        return req

    def observe(self, observation: Any, **kwargs) -> None:
        """Sends an observation ahead of the next predict() (observe_only) and returns at once:
        the server prepares and encodes it meanwhile, so the next predict() carries only its
        newest frame and waits for that frame's encoding alone. The weights (and profile) should
        be those of the predict() that follows, which decide the experts that encode it."""
        with self._lock:
            req = self._session_request(observation, kwargs)
            req.observe_only = True
            self._requests.put(req)
            self._unanswered += 1

    def predict(self, observation: Any, **kwargs) -> PredictResult:
        """Sends the newest observation (or a list) and waits for its chunk."""
        with self._lock:
            req = self._session_request(observation, kwargs)
            give_up = time.monotonic() + self.reconnect_s
            while True:
                self._requests.put(req)
                try:
                    for _ in range(self._unanswered):  # the answers to observe(), in order
                        next(self._call)
                        self._unanswered -= 1
                    return PredictResult.from_proto(next(self._call))
                except grpc.RpcError as e:
                    if e.code() not in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.CANCELLED) or \
                            time.monotonic() > give_up:
                        raise
                self.reconnects += 1
                time.sleep(0.05)
                self._open()  # a fresh session has no history: send what we kept
                del req.observations[:]
                req.observations.extend(self._history)

    def close(self) -> None:
        self._requests.put(None)
        try:
            for _ in self._call:
                pass
        except grpc.RpcError:
            pass

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read(path: Optional[str]) -> Optional[bytes]:
    if not path:
        return None
    with open(path, "rb") as f:
        return f.read()


class PolicyClient:
    """The Python client. With `ca` (and for mTLS `cert` + `key`) it speaks TLS; with `token` (or
    the OMNID_TOKEN environment variable) every call carries `authorization: Bearer <token>`.
    Calls that name a robot also carry `x-omnid-robot-id`, which a load balancer hashes on."""

    def __init__(self, address: str = "127.0.0.1:50051", timeout: Optional[float] = 30.0,
                 max_message_bytes: int = 64 << 20, ca: Optional[str] = None, cert: Optional[str] = None,
                 key: Optional[str] = None, token: Optional[str] = None, server_name: Optional[str] = None):
        opts = [("grpc.max_send_message_length", max_message_bytes),
                ("grpc.max_receive_message_length", max_message_bytes)]
        if server_name:
            opts.append(("grpc.ssl_target_name_override", server_name))
        if ca or cert:
            creds = grpc.ssl_channel_credentials(root_certificates=_read(ca), private_key=_read(key),
                                                 certificate_chain=_read(cert))
            self.channel = grpc.secure_channel(address, creds, options=opts)
        else:
            self.channel = grpc.insecure_channel(address, options=opts)
        self.token = token if token is not None else os.environ.get("OMNID_TOKEN", "")
        self.stub = pb_grpc.PolicyServiceStub(self.channel)
        self.health_stub = health_pb2_grpc.HealthStub(self.channel)
        self.timeout = timeout

    def _metadata(self, robot_id: str = ""):
        md = []
        if self.token:
            md.append(("authorization", "Bearer " + self.token))
        if robot_id:
            md.append(("x-omnid-robot-id", robot_id))
        return md

    def close(self) -> None:
        self.channel.close()

    def __enter__(self) -> "PolicyClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def health(self, service: str = "", timeout: Optional[float] = None) -> str:
        r = self.health_stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=timeout or self.timeout,
                                   metadata=self._metadata())
        return health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)

    def wait_ready(self, timeout: float = 30.0) -> None:
        grpc.channel_ready_future(self.channel).result(timeout=timeout)

    def list_policies(self) -> List[str]:
        return list(self.stub.ListPolicies(pb.ListPoliciesRequest(), timeout=self.timeout,
                                           metadata=self._metadata()).policies)

    def describe(self, policy: str) -> Dict[str, Any]:
        d = self.stub.DescribePolicy(pb.DescribePolicyRequest(policy=policy), timeout=self.timeout,
                                     metadata=self._metadata())
        return json_format.MessageToDict(d, preserving_proto_field_name=True, including_default_value_fields=True)

    def predict(self, policy: str, observations: Sequence[Any], *, weights: Optional[Mapping[str, float]] = None,
                profile: Optional[str] = None, sampler: Optional[Mapping[str, Any]] = None,
                seed: Optional[int] = None, robot_id: str = "", episode_id: str = "",
                composition: Optional[str] = None, experiment: str = "", priority: int = 0,
                image_encoding: Optional[str] = None, timeout: Optional[float] = None,
                real_time: Optional[Mapping[str, Any]] = None) -> PredictResult:
        req = _request(policy, observations, weights=weights, profile=profile, sampler=sampler, seed=seed,
                       robot_id=robot_id, episode_id=episode_id, composition=composition,
                       experiment=experiment, priority=priority, image_encoding=image_encoding,
                       real_time=real_time)
        return self.predict_request(req, timeout)

    def predict_request(self, req: pb.PredictRequest, timeout: Optional[float] = None) -> PredictResult:
        return PredictResult.from_proto(self.stub.Predict(req, timeout=timeout or self.timeout,
                                                          metadata=self._metadata(req.robot_id)))

    def session(self, policy: str, robot_id: str, episode_id: str = "", timeout: Optional[float] = None,
                reconnect_s: float = 5.0, **defaults) -> Session:
        """Opens a StreamPredict session; keyword defaults (weights, sampler, ...) apply to each call."""
        return Session(self, policy, robot_id, episode_id, timeout, defaults, reconnect_s=reconnect_s)

    def reload(self) -> int:
        """Admin: reloads the server's configuration; returns the generation now serving."""
        return int(self.stub.Reload(pb.ReloadRequest(), timeout=self.timeout, metadata=self._metadata()).generation)

    def report_outcome(self, experiment: str, *, robot_id: str, episode_id: str, success: bool,
                       reward: Optional[float] = None, metrics: Optional[Mapping[str, float]] = None) -> Dict[str, Any]:
        req = pb.ReportOutcomeRequest(experiment=experiment, robot_id=robot_id, episode_id=episode_id,
                                      success=bool(success),
                                      reward=float(reward if reward is not None else (1.0 if success else 0.0)))
        for k, v in (metrics or {}).items():
            req.metrics[k] = float(v)
        r = self.stub.ReportOutcome(req, timeout=self.timeout, metadata=self._metadata(robot_id))
        return dict(duplicate=r.duplicate, arm=r.arm)

    def get_experiment(self, name: str) -> Dict[str, Any]:
        r = self.stub.GetExperiment(pb.GetExperimentRequest(name=name), timeout=self.timeout,
                                    metadata=self._metadata())
        arms = {}
        for a in r.arms:
            arms[a.name] = dict(episodes=a.episodes, successes=a.successes, success_rate=a.success_rate,
                                ci95=(a.ci95_low, a.ci95_high), mean_reward=a.mean_reward,
                                traffic_share=a.traffic_share, latency_p50_ms=a.latency_p50_ms,
                                latency_p95_ms=a.latency_p95_ms, p_value_vs_control=a.p_value_vs_control,
                                weights=dict(a.weights))
        return dict(name=r.name, policy=r.policy, mode=r.mode, control_arm=r.control_arm, arms=arms)
