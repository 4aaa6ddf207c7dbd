"""deploy/k8s: every manifest against the Kubernetes schemas kubernetes-validate ships (strict:
an unknown field fails), pinned to one Kubernetes version; the kustomization lists exactly the
files there; the probes, the autoscaler's metric and the settings are real (a scheduler started
here answers the probe paths and exports the metric); a broken manifest fails."""

from __future__ import annotations

from pathlib import Path

import kubernetes_validate
import pytest
import yaml
from deploykit import K8S, settings_read_by_code

#: a version kubernetes-validate ships schemas for (the oldest one still maintained upstream
#: when this was written); the manifests use only GA APIs of it
KUBERNETES_VERSION = "1.31.0"
MANIFESTS = sorted(p for p in K8S.glob("*.yaml") if p.name != "kustomization.yaml")


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML keeps the last of two equal keys silently; a manifest with a duplicate key is wrong."""


def _mapping(loader, node, deep=False):
    keys = [loader.construct_object(k, deep=deep) for k, _ in node.value]
    dupes = {k for k in keys if keys.count(k) > 1}
    if dupes:
        raise yaml.constructor.ConstructorError(None, None, f"duplicate key {sorted(dupes)}", node.start_mark)
    return loader.construct_mapping(node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def load(path: Path) -> list[dict]:
    return [d for d in yaml.load_all(path.read_text(), Loader=_UniqueKeyLoader) if d]


def validate_file(path: Path) -> list[str]:
    """Schema errors of every resource in the file, each naming file, resource and field."""
    errors = []
    try:
        docs = load(path)
    except yaml.YAMLError as e:
        return [f"{path.name}: {e}"]
    for doc in docs:
        name = f"{doc.get('kind')}/{doc.get('metadata', {}).get('name')}"
        try:
            kubernetes_validate.validate(doc, KUBERNETES_VERSION, strict=True)
        except kubernetes_validate.ValidationError as e:
            where = ".".join(str(p) for p in e.path) or "(top)"
            errors.append(f"{path.name}: {name}: {where}: {e.message}")
        except kubernetes_validate.SchemaNotFoundError as e:
            errors.append(f"{path.name}: {name}: {e.message}")
    return errors


def resources() -> dict[tuple[str, str], dict]:
    return {(d["kind"], d["metadata"]["name"]): d for p in MANIFESTS for d in load(p)}


def test_the_pinned_version_is_shipped():
    assert KUBERNETES_VERSION in kubernetes_validate.utils.all_versions()


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.name)
def test_manifest_is_valid_in_strict_mode(path):
    assert validate_file(path) == []


def test_the_kustomization_lists_every_manifest():
    k = load(K8S / "kustomization.yaml")[0]
    assert k["kind"] == "Kustomization"
    assert sorted(k["resources"]) == sorted(p.name for p in MANIFESTS)


def _misspelt_field(spec, container):
    spec["replica"] = spec.pop("replicas")


def _probe_without_port(spec, container):
    container["readinessProbe"] = {"httpGet": {"path": "/api/v1/health"}}


def _limit_of_wrong_type(spec, container):
    container["resources"]["limits"]["memory"] = ["8Gi"]


@pytest.mark.parametrize(
    ("defect", "named"),
    [
        (_misspelt_field, "'replica' was unexpected"),
        (_probe_without_port, "readinessProbe.httpGet: 'port' is a required"),
        (_limit_of_wrong_type, "resources.limits.memory"),
    ],
    ids=["misspelt field", "probe without a port", "limit of the wrong type"],
)
def test_a_broken_manifest_fails(tmp_path, defect, named):
    """Shown once per kind of defect: the error names the file, the resource and the field."""
    docs = load(K8S / "worker-deployment.yaml")
    spec = docs[0]["spec"]
    defect(spec, spec["template"]["spec"]["containers"][0])
    broken = tmp_path / "worker-deployment.yaml"
    broken.write_text(yaml.safe_dump_all(docs))
    errors = validate_file(broken)
    assert len(errors) == 1 and errors[0].startswith("worker-deployment.yaml: Deployment/bakefarm-worker: "), errors
    assert named in errors[0], errors


def test_a_duplicate_key_fails(tmp_path):
    path = tmp_path / "configmap.yaml"
    path.write_text((K8S / "configmap.yaml").read_text() + "  BAKEFARM_LOG_LEVEL: DEBUG\n")
    assert "duplicate key ['BAKEFARM_LOG_LEVEL']" in validate_file(path)[0]


def _containers(res):
    for (kind, _), d in res.items():
        if kind == "Deployment":
            yield d, d["spec"]["template"]["spec"]["containers"]


def test_wiring_selectors_secrets_and_resources():
    res = resources()
    sched, worker = res[("Deployment", "bakefarm-scheduler")], res[("Deployment", "bakefarm-worker")]
    svc = res[("Service", "bakefarm-scheduler")]
    assert svc["spec"]["selector"].items() <= sched["spec"]["template"]["metadata"]["labels"].items()
    pdb = res[("PodDisruptionBudget", "bakefarm-worker")]
    assert pdb["spec"]["selector"]["matchLabels"].items() <= worker["spec"]["template"]["metadata"]["labels"].items()
    hpa = res[("HorizontalPodAutoscaler", "bakefarm-worker")]
    assert hpa["spec"]["scaleTargetRef"] == {"apiVersion": "apps/v1", "kind": "Deployment", "name": "bakefarm-worker"}
    secret_keys = set(res[("Secret", "bakefarm-secrets")]["stringData"])
    config = res[("ConfigMap", "bakefarm-scheduler")]["data"]
    read = settings_read_by_code()
    for deployment, containers in _containers(res):
        name = deployment["metadata"]["name"]
        assert deployment["spec"]["template"]["spec"]["securityContext"]["runAsNonRoot"] is True
        for c in containers:
            assert {"cpu", "memory"} <= set(c["resources"]["requests"]), f"{name}: no requests"
            assert "memory" in c["resources"]["limits"], f"{name}: no memory limit"
            for env in c.get("env", []):
                ref = env.get("valueFrom", {}).get("secretKeyRef")
                if ref:  # tokens come from the Secret, never a literal value
                    assert ref["name"] == "bakefarm-secrets" and ref["key"] in secret_keys, f"{name}: {env}"
                if env["name"].startswith("BAKEFARM_"):
                    assert env["name"] in read, f"{name}: {env['name']} is read by no code"
            for source in c.get("envFrom", []):
                assert source["configMapRef"]["name"] == "bakefarm-scheduler"
    for var in config:
        assert not var.startswith("BAKEFARM_") or var in read, f"configmap.yaml: {var} is read by no code"
    for kind, name in (("Service", "bakefarm-postgres"), ("Service", "bakefarm-s3")):
        assert "selector" not in res[(kind, name)]["spec"]  # outside the cluster
    assert res[("Service", "bakefarm-postgres")]["spec"]["type"] == "ExternalName"
    assert "bakefarm-postgres" in config["BAKEFARM_DB_URL"] and "bakefarm-s3" in config["BAKEFARM_STORE"]


def test_probe_paths_and_the_scaling_metric_are_real(tmp_path):
    """A scheduler (SQLite, a local store) answers each probe path of the manifests with 200 and
    its /metrics exports the gauge the autoscaler scales on."""
    from fastapi.testclient import TestClient

    from bakefarm_service.app import create_app
    from bakefarm_service.settings import Settings

    res = resources()
    container = res[("Deployment", "bakefarm-scheduler")]["spec"]["template"]["spec"]["containers"][0]
    paths = {container[p]["httpGet"]["path"] for p in ("startupProbe", "readinessProbe", "livenessProbe")}
    assert paths == {"/api/v1/health", "/openapi.json"}
    metric = res[("HorizontalPodAutoscaler", "bakefarm-worker")]["spec"]["metrics"][0]["external"]["metric"]["name"]
    settings = Settings(data_dir=tmp_path, worker_token="w" * 16, submit_token="s" * 16)
    with TestClient(create_app(settings)) as client:
        for path in sorted(paths):
            assert client.get(path).status_code == 200, path
        body = client.get("/metrics").text
    assert f"\n{metric} " in body or body.startswith(f"{metric} "), f"/metrics has no {metric}"
