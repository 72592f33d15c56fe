"""The deploy files, checked offline by what would reject them: HAProxy's own parser, the
Kubernetes manifests' invariants (probes on the server's real ports and health names, selectors
that match, a grace period longer than the server's drain) and a client-side dry run of the
ConfigMap: its server.yaml, policies and experiment loaded by omnid-server --check against the
repository's models (and a real PostgreSQL for the outcome store when installed)."""
from __future__ import annotations

import pathlib
import shutil
import subprocess

import pytest

from fleet import Postgres, have_fleet_tools
from omnid_testing import BUILD, REPO, require_binary

yaml = pytest.importorskip("yaml")
K8S = REPO / "deploy" / "k8s"


def manifests():
    kust = yaml.safe_load((K8S / "kustomization.yaml").read_text())
    docs = {}
    for f in kust["resources"]:
        for d in yaml.safe_load_all((K8S / f).read_text()):
            docs[d["kind"]] = d
    listed = set(kust["resources"])
    on_disk = {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}
    assert listed == on_disk, f"kustomization.yaml lists {sorted(listed)}, the folder has {sorted(on_disk)}"
    return docs


def port_of(address: str) -> int:
    return int(address.rsplit(":", 1)[1])


def test_haproxy_accepts_the_shipped_config():
    if shutil.which("haproxy") is None:
        pytest.skip("haproxy not installed")
    r = subprocess.run(["haproxy", "-c", "-f", str(REPO / "deploy" / "haproxy" / "haproxy.cfg")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr


def test_manifests_match_the_server_they_run():
    docs = manifests()
    dep, svc, pdb, cm = docs["Deployment"], docs["Service"], docs["PodDisruptionBudget"], docs["ConfigMap"]
    server = yaml.safe_load(cm["data"]["server.yaml"])
    labels = dep["spec"]["template"]["metadata"]["labels"]
    for name, selector in (("Deployment", dep["spec"]["selector"]["matchLabels"]), ("Service", svc["spec"]["selector"]),
                           ("PodDisruptionBudget", pdb["spec"]["selector"]["matchLabels"])):
        assert all(labels.get(k) == v for k, v in selector.items()), f"{name} selector {selector} misses pods {labels}"
    pod = dep["spec"]["template"]["spec"]
    (c,) = pod["containers"]
    ports = {p["name"]: p["containerPort"] for p in c["ports"]}
    assert ports["grpc"] == port_of(server["listen"])
    assert ports["metrics"] == port_of(server["metrics_listen"])
    assert ports["agent"] == port_of(server["health_agent_listen"])
    assert str(ports["metrics"]) == dep["spec"]["template"]["metadata"]["annotations"]["prometheus.io/port"]
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        assert c[probe]["grpc"]["port"] == ports["grpc"], probe  # grpc probes take a number only
    assert c["readinessProbe"]["grpc"].get("service", "") == ""  # NOT_SERVING while draining
    assert c["livenessProbe"]["grpc"]["service"] == "liveness"  # SERVING until exit (server/main.cc)
    limits = server["limits"]
    assert pod["terminationGracePeriodSeconds"] > limits["drain_delay_s"] + limits["drain_timeout_s"]
    assert dep["spec"]["strategy"]["rollingUpdate"]["maxUnavailable"] == 0
    assert pdb["spec"]["maxUnavailable"] == 1
    mounts = {m["name"]: m["mountPath"] for m in c["volumeMounts"]}
    assert c["args"] == ["--config", mounts["config"] + "/server.yaml"]
    assert server["model_repository"] == mounts["models"]
    for f in server["policies"] + server["experiments"]:
        assert f in cm["data"], f"server.yaml names {f}, the ConfigMap has no such key"
    req, lim = c["resources"]["requests"], c["resources"]["limits"]
    assert "cpu" in req and "memory" in req and "memory" in lim
    mib = lambda q: int(q[:-2]) * (1024 if q.endswith("Gi") else 1)  # noqa: E731
    assert mib(lim["memory"]) >= mib(req["memory"])
    svc_ports = {p["name"]: p["targetPort"] for p in svc["spec"]["ports"]}
    assert set(svc_ports.values()) <= set(ports), svc_ports
    assert svc["spec"]["clusterIP"] == "None"  # HAProxy hashes robots over the pods' own addresses


def dry_run(tmp_path: pathlib.Path, data: dict, dsn: str) -> subprocess.CompletedProcess:
    for name, text in data.items():
        (tmp_path / name).write_text(text)
    server = yaml.safe_load(data["server.yaml"])
    server["plugin_dirs"] = [str(BUILD / "plugins")]
    server["model_repository"] = str(REPO / "config" / "models")
    if dsn:
        server["outcomes"]["dsn"] = dsn
    else:
        server["outcomes"] = {"backend": "sqlite", "path": ":memory:"}
    (tmp_path / "server.yaml").write_text(yaml.safe_dump(server))
    return subprocess.run([str(require_binary("omnid-server")), "--config", str(tmp_path / "server.yaml"), "--check"],
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def dsn():
    if have_fleet_tools():
        yield ""
        return
    pg = Postgres()
    yield pg.dsn
    pg.stop()


def test_the_configmap_loads_in_omnid_server(tmp_path, dsn):
    data = manifests()["ConfigMap"]["data"]
    r = dry_run(tmp_path, data, dsn)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "policy 'lift_gated' loads" in r.stdout


def test_the_dry_run_rejects_a_broken_configmap(tmp_path, dsn):
    data = dict(manifests()["ConfigMap"]["data"])
    data["lift.yaml"] = data["lift.yaml"].replace("lift_state]", "lift_stat]")
    r = dry_run(tmp_path, data, dsn)
    assert r.returncode != 0
    assert "lift_stat" in r.stderr, r.stderr


def test_kustomize_renders_the_manifests():
    kubectl = shutil.which("kubectl")
    if kubectl is None:
        pytest.skip("kubectl not installed (optional)")
    r = subprocess.run([kubectl, "kustomize", str(K8S)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    kinds = [d["kind"] for d in yaml.safe_load_all(r.stdout)]
    assert sorted(kinds) == sorted(["Namespace", "ConfigMap", "PersistentVolumeClaim", "Deployment", "Service",
                                    "PodDisruptionBudget"])
