"""The PyTorch-eager baseline for omnid-bench: omnid.v1.PolicyService served the usual way.

    PYTHONPATH=training:build/python /usr/bin/python3 bench/torch_policy_server.py \
        --config bench/omnid_bench/configs/.../server.yaml --listen 127.0.0.1:0

Loads the policies of an omnid server.yaml, each expert from its folder (dp_native experts with
omnid_train.load_expert; Gaussian reference experts in closed form), and answers Predict,
StreamPredict and DescribePolicy. Each request is computed on its own (no batching across
requests), on a grpc.server ThreadPoolExecutor, with torch.set_num_threads(2) -- as LeRobot's and
openpi's policy servers work. Preprocessing is the server's (docs/training.md, omnid_train's
pointcloud.py): PNG/raw decode, depth to a world-frame point cloud cropped to the expert's box and
subsampled with a per-request seed; sampling is the server's DDIM/DDPM with diffusers' 'leading'
spacing, convex composition, actions un-normalized with the experts' shared statistics.
Prints "torch-policy-server: listening on HOST:PORT" then "torch-policy-server: serving".
"""
import argparse
import io
import math
import os
import signal
import sys
import threading
from concurrent import futures

import numpy as np
import torch
import yaml

import grpc
from omnid.v1 import policy_pb2, policy_pb2_grpc


def _load_yaml(path):
    with open(path) as f:
        return yaml.safe_load(f) or {}


def _resolve(base, p):
    return p if os.path.isabs(p) else os.path.normpath(os.path.join(base, p))


def alphas_cumprod(schedule):
    n = int(schedule.get("num_train_timesteps", 100))
    beta = schedule.get("beta_schedule", "squaredcos_cap_v2")
    if beta == "squaredcos_cap_v2":
        def ab(t):
            return math.cos((t + 0.008) / 1.008 * math.pi / 2) ** 2
        betas = torch.tensor([min(1 - ab((i + 1) / n) / ab(i / n), 0.999) for i in range(n)], dtype=torch.float32)
    elif beta == "linear":
        betas = torch.linspace(float(schedule.get("beta_start", 1e-4)), float(schedule.get("beta_end", 0.02)), n,
                               dtype=torch.float32)
    else:
        raise ValueError("unknown beta_schedule %r" % beta)
    return torch.cumprod(1.0 - betas, dim=0).to(torch.float64)


class GaussianExpert:
    """The gaussian plugin's exact epsilon: sqrt(1-a)(x - sqrt(a) mu) / (a s^2 + 1 - a)."""

    def __init__(self, d):
        self.d = d
        self.horizon, self.action_dim = int(d["horizon"]), int(d["action_dim"])
        mean = d["mean"]
        mean = [mean] * self.action_dim if not isinstance(mean, list) else mean
        if len(mean) == self.action_dim:
            mean = mean * self.horizon
        self.mu = torch.tensor(mean, dtype=torch.float32).reshape(self.horizon, self.action_dim)
        self.std = float(d["std"])
        self.acp = alphas_cumprod(d.get("schedule", {}))
        self.cameras = []
        self.proprio_dim = int(d.get("state_dim", 0))

    def encode(self, obs):
        return torch.zeros(1, 1)

    def predict(self, x, t, cond):
        a = float(self.acp[int(t[0])])
        return math.sqrt(1 - a) * (x - math.sqrt(a) * self.mu) / (a * self.std ** 2 + 1 - a)

    def unnormalize_action(self, a):
        return a


class NativeExpert:
    def __init__(self, folder, d):
        from omnid_train.export import load_expert
        self.model = load_expert(folder)
        self.d = d
        self.cfg = self.model.cfg
        self.horizon, self.action_dim = self.cfg.horizon, self.cfg.action_dim
        self.inputs = d.get("inputs", [])
        self.cameras = list(self.cfg.cameras)
        self.proprio_dim = self.cfg.proprio_dim

    def encode(self, obs):
        return self.model.encode(obs)

    def predict(self, x, t, cond):
        return self.model.predict(x, t, cond)

    def unnormalize_action(self, a):
        return self.model.unnormalize_action(a)


def decode_rgb(img):
    if img.encoding == policy_pb2.IMAGE_ENCODING_RGB8:
        return np.frombuffer(img.data, dtype=np.uint8).reshape(img.height, img.width, 3)
    from PIL import Image
    return np.asarray(Image.open(io.BytesIO(img.data)).convert("RGB"))


def decode_depth(d):
    if d.encoding == policy_pb2.DEPTH_ENCODING_FLOAT32_M:
        return np.frombuffer(d.data, dtype=np.float32).reshape(d.height, d.width)
    from PIL import Image
    mm = np.asarray(Image.open(io.BytesIO(d.data)), dtype=np.float32)
    return mm / 1000.0


class Policy:
    def __init__(self, path, model_repo):
        d = _load_yaml(path)
        self.name = d["name"]
        self.expert_names, self.experts = [], []
        for e in d["experts"]:
            folder = _resolve(model_repo, e["model"])
            ed = _load_yaml(os.path.join(folder, "expert.yaml"))
            if ed.get("plugin") == "dp_native":
                ex = NativeExpert(folder, ed)
            elif ed.get("plugin") == "gaussian":
                ex = GaussianExpert(ed)
            else:
                raise ValueError("%s: plugin %r not supported by the PyTorch baseline" % (folder, ed.get("plugin")))
            self.expert_names.append(e["name"])
            self.experts.append(ex)
        w = d.get("weights") or {n: 1.0 for n in self.expert_names}
        self.weights = [float(w.get(n, 0.0)) for n in self.expert_names]
        s = d.get("sampler") or {}
        self.sampler_kind, self.sampler_steps = s.get("kind", "ddim"), int(s.get("steps", 10))
        e0 = self.experts[0]
        self.horizon, self.action_dim = e0.horizon, e0.action_dim
        self.n_obs_steps = int(e0.d.get("n_obs_steps", 2))
        self.n_action_steps = int(e0.d.get("n_action_steps", 8))
        self.dt = float(e0.d.get("dt", 0.1))
        self.schedule = e0.d.get("schedule", {})
        self.acp = alphas_cumprod(self.schedule)
        self.T = len(self.acp)
        self.clip = bool(self.schedule.get("clip_sample", True))
        self.clip_range = float(self.schedule.get("clip_sample_range", 1.0))

    def describe(self):
        out = policy_pb2.PolicyDescription(name=self.name, action_dim=self.action_dim, horizon=self.horizon,
                                           n_obs_steps=self.n_obs_steps, n_action_steps=self.n_action_steps,
                                           dt=self.dt, num_train_timesteps=self.T,
                                           prediction_type=self.schedule.get("prediction_type", "epsilon"),
                                           beta_schedule=self.schedule.get("beta_schedule", ""))
        cams = {}
        for name, ex in zip(self.expert_names, self.experts):
            ed = out.experts.add(name=name, plugin=ex.d.get("plugin", ""), modality=ex.d.get("modality", "state"),
                                 proprio_dim=ex.proprio_dim)
            modality = ex.d.get("modality", "state")
            for cam in ex.cameras:
                rgb, depth = modality == "rgb", modality in ("depth", "pointcloud")
                ed.cameras.add(name=cam, width=84, height=84, rgb=rgb, depth=depth)
                c = cams.setdefault(cam, [False, False])
                c[0] |= rgb
                c[1] |= depth
            out.proprio_dim = max(out.proprio_dim, ex.proprio_dim)
        for cam, (rgb, depth) in cams.items():
            out.cameras.add(name=cam, width=84, height=84, rgb=rgb, depth=depth)
        for n, w in zip(self.expert_names, self.weights):
            out.default_weights[n] = w
        return out

    def obs_tensors(self, ex, history, seed):
        """The inputs one expert declares, (1, n_obs_steps, ...), from the last observations."""
        obs = {}
        for spec in getattr(ex, "inputs", []):
            kind = spec["kind"]
            if kind == "rgb":
                cam = spec["camera"]
                obs[spec["name"]] = torch.from_numpy(
                    np.stack([decode_rgb(o.views[cam].rgb) for o in history])[None].copy())
            elif kind == "pointcloud":
                from omnid_train.pointcloud import depth_to_pointcloud_batch
                cams = spec["camera"].split(",")
                depths = [np.stack([decode_depth(o.views[c].depth) for o in history]) for c in cams]
                intr = [np.array([[o.views[c].intrinsics.fx, o.views[c].intrinsics.fy, o.views[c].intrinsics.cx,
                                   o.views[c].intrinsics.cy] for o in history]) for c in cams]
                ext = [np.array([list(o.views[c].extrinsics) or list(np.eye(4).ravel()) for o in history])
                       for c in cams]
                rng = np.random.default_rng(seed)
                pts = depth_to_pointcloud_batch(depths, intr, ext, spec["bounds_min"], spec["bounds_max"],
                                                int(spec["num_points"]), rng)
                obs["pointcloud"] = torch.from_numpy(pts)[None]
            elif kind == "proprio":
                obs["proprio"] = torch.tensor([[list(o.proprio) for o in history]], dtype=torch.float32)
            else:
                obs[spec["name"]] = torch.tensor([[list(o.extra[spec["name"]].values) for o in history]],
                                                 dtype=torch.float32)
        return obs

    @torch.no_grad()
    def predict(self, request, history):
        if len(history) == 0:
            raise ValueError("no observations")
        hist = list(history[-self.n_obs_steps:])
        while len(hist) < self.n_obs_steps:
            hist.insert(0, hist[0])
        seed = request.seed if request.HasField("seed") else int.from_bytes(os.urandom(8), "little") >> 1
        weights = list(self.weights)
        if request.weights:
            weights = [float(request.weights.get(n, 0.0)) for n in self.expert_names]
        total = sum(weights)
        weights = [w / total for w in weights]
        kind = request.sampler.kind or self.sampler_kind
        steps = int(request.sampler.steps or self.sampler_steps)
        active = [(w, ex) for w, ex in zip(weights, self.experts) if w > 0]
        conds = [ex.encode(self.obs_tensors(ex, hist, seed)) for _, ex in active]
        g = torch.Generator().manual_seed(seed % (1 << 63))
        x = torch.randn((1, self.horizon, self.action_dim), generator=g)
        ratio = self.T // steps
        for k in range(steps - 1, -1, -1):
            t = k * ratio
            tt = torch.full((1,), t, dtype=torch.long)
            eps = sum(w * ex.predict(x, tt, c) for (w, ex), c in zip(active, conds))
            a_t = float(self.acp[t])
            a_prev = float(self.acp[t - ratio]) if t - ratio >= 0 else 1.0
            x0 = (x - math.sqrt(1 - a_t) * eps) / math.sqrt(a_t)
            if self.clip:
                x0 = x0.clamp(-self.clip_range, self.clip_range)
            if kind == "ddpm":
                cur_alpha = a_t / a_prev
                cur_beta = 1 - cur_alpha
                x = (math.sqrt(a_prev) * cur_beta / (1 - a_t)) * x0 + \
                    (math.sqrt(cur_alpha) * (1 - a_prev) / (1 - a_t)) * x
                if t > 0:
                    var = max((1 - a_prev) / (1 - a_t) * cur_beta, 1e-20)
                    x = x + math.sqrt(var) * torch.randn(x.shape, generator=g)
            else:
                x = math.sqrt(a_prev) * x0 + math.sqrt(1 - a_prev) * eps
        actions = self.experts[0].unnormalize_action(x)[0]
        resp = policy_pb2.PredictResponse(horizon=self.horizon, action_dim=self.action_dim,
                                          n_action_steps=self.n_action_steps, dt=self.dt, seed=seed,
                                          policy=self.name, robot_id=request.robot_id,
                                          episode_id=request.episode_id, weight_source="default")
        resp.actions.extend(actions.reshape(-1).tolist())
        for n, w in zip(self.expert_names, weights):
            resp.applied_weights[n] = w
        return resp


class Service(policy_pb2_grpc.PolicyServiceServicer):
    def __init__(self, policies):
        self.policies = policies

    def _policy(self, name, context):
        p = self.policies.get(name)
        if p is None:
            context.abort(grpc.StatusCode.NOT_FOUND, "policy '%s' not found" % name)
        return p

    def Predict(self, request, context):
        p = self._policy(request.policy, context)
        try:
            return p.predict(request, list(request.observations))
        except (ValueError, KeyError) as e:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(e))

    def StreamPredict(self, request_iterator, context):
        history = []
        for request in request_iterator:
            p = self._policy(request.policy, context)
            history = (history + list(request.observations))[-p.n_obs_steps:]
            try:
                yield p.predict(request, history)
            except (ValueError, KeyError) as e:
                context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(e))

    def ListPolicies(self, request, context):
        return policy_pb2.ListPoliciesResponse(policies=sorted(self.policies))

    def DescribePolicy(self, request, context):
        return self._policy(request.policy, context).describe()


def load_policies(config_path):
    cfg = _load_yaml(config_path)
    base = os.path.dirname(os.path.abspath(config_path))
    repo = _resolve(base, cfg.get("model_repository", "models"))
    files = []
    for p in cfg.get("policies", []):
        p = _resolve(base, p)
        if os.path.isdir(p):
            files += [os.path.join(p, f) for f in sorted(os.listdir(p)) if f.endswith((".yaml", ".yml"))]
        else:
            files.append(p)
    policies = {}
    for f in files:
        pol = Policy(f, repo)
        policies[pol.name] = pol
    return policies


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--listen", default="127.0.0.1:0")
    ap.add_argument("--workers", type=int, default=8, help="grpc ThreadPoolExecutor size")
    ap.add_argument("--torch-threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.torch_threads)
    policies = load_policies(args.config)
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=args.workers),
                         options=[("grpc.max_receive_message_length", 64 << 20)])
    policy_pb2_grpc.add_PolicyServiceServicer_to_server(Service(policies), server)
    port = server.add_insecure_port(args.listen)
    if port == 0:
        print("torch-policy-server: cannot listen on %s" % args.listen, file=sys.stderr)
        return 1
    server.start()
    host = args.listen.rsplit(":", 1)[0]
    print("torch-policy-server: listening on %s:%d" % (host, port), flush=True)
    print("torch-policy-server: serving", flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    stop.wait()
    server.stop(grace=5).wait()
    print("torch-policy-server: stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
