"""Item 1: TLS (and mutual TLS), per-robot tokens, the exposure rule, open health, reflection."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import grpc
import pytest
import yaml
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)
from server_certs import make_pki
from server_scene import SMALL_YAML, START, scene_cloud

from genmos.client import errors as CE
from genmos.client.client import GenMOSClient
from genmos.errors import InvalidInputError
from genmos.server.app import ServerConfigError, ServerSettings, create_server
from genmos.server.auth import TokenTable

TOKEN_A = "robot-a-token-0123456789"
TOKEN_B = "robot-b-token-0123456789"
TOKEN_OPS = "ops-token-0123456789abcdef"


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pki")
    paths = make_pki(folder)
    (folder / "ops.token").write_text(TOKEN_OPS + "\n")
    tokens = {"tokens": [
        {"name": "a", "token": TOKEN_A, "robots": ["robot-a"]},
        {"name": "b", "sha256": hashlib.sha256(TOKEN_B.encode()).hexdigest(), "robots": ["robot-b"]},
        {"name": "ops", "token_file": "ops.token", "robots": [], "see_all": True, "reset": True},  # beside the file
    ]}
    paths["tokens"] = folder / "tokens.yaml"
    paths["tokens"].write_text(yaml.safe_dump(tokens))
    for name, token in (("a", TOKEN_A), ("b", TOKEN_B), ("bad", "not-a-known-token-123")):
        (folder / f"{name}.token").write_text(token)
        paths[f"token_{name}"] = folder / f"{name}.token"
    return paths


@pytest.fixture(scope="module")
def tls_server(pki):
    settings = ServerSettings(
        port=0, tls_cert=str(pki["server_cert"]), tls_key=str(pki["server_key"]), auth_tokens=str(pki["tokens"])
    )
    srv, port = create_server(settings)
    yield srv, port
    srv.stop(0)


def _client(pki, port, token=None, **kw) -> GenMOSClient:
    return GenMOSClient(
        f"localhost:{port}", timeout=20, tls_ca=pki["ca"], token_file=pki[f"token_{token}"] if token else None,
        retries=0, **kw,
    )


def _every_rpc(c: GenMOSClient, rid: str):
    return [
        lambda: c.create_agent(rid, SMALL_YAML),
        lambda: c.update_search_region(rid, scene_cloud(), START),
        lambda: c.process_observation(rid, START),
        lambda: c.create_planner(rid),
        lambda: c.plan_action(rid),
        lambda: c.get_object_beliefs(rid),
        lambda: c.get_robot_belief(rid),
        lambda: next(iter(c.listen_server(rid))),
        lambda: c.delete_agent(rid),
        lambda: c.reset(),
    ]


def test_exposure_rule_refuses_before_binding(pki):
    with pytest.raises(ServerConfigError, match=r"refusing to serve 0\.0\.0\.0 without TLS .* and tokens"):
        create_server(ServerSettings(host="0.0.0.0", port=0))
    with pytest.raises(ServerConfigError, match=r"without tokens \(--auth-tokens\)"):
        create_server(ServerSettings(host="0.0.0.0", port=0, tls_cert=str(pki["server_cert"]),
                                     tls_key=str(pki["server_key"])))
    # allowed: loopback, --insecure, or TLS + tokens
    for s in (ServerSettings(host="::1"), ServerSettings(host="localhost"), ServerSettings(host="10.1.2.3", insecure=True),
              ServerSettings(host="10.1.2.3", tls_cert="c", tls_key="k", auth_tokens="t")):
        s.check()
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-m", "genmos.cli", "serve", "--host", "0.0.0.0", "--port", "0"],
                          cwd=root, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "refusing to serve 0.0.0.0" in proc.stderr and "--insecure" in proc.stderr


def test_token_acts_only_for_its_robots(pki, tls_server):
    _, port = tls_server
    with _client(pki, port, "a") as a, _client(pki, port, "b") as b:
        assert a.create_agent("robot-a", SMALL_YAML) == ["cup", "book"]
        assert a.update_search_region("robot-a", scene_cloud(), START).created
        assert b.create_agent("robot-b", SMALL_YAML)
        for call in _every_rpc(a, "robot-b")[:-1]:  # robot A's token on robot B
            with pytest.raises(CE.PermissionDeniedError, match="robot 'robot-b'"):
                call()
        with pytest.raises(CE.PermissionDeniedError, match="Reset"):
            a.reset()
        assert a.get_robot_belief("robot-a").state == "ready"  # still there, untouched by B's refusals
        with pytest.raises(CE.FailedPreconditionError, match="no search region"):  # B's own token gets past auth
            b.get_robot_belief("robot-b")
        with pytest.raises(CE.PermissionDeniedError):
            b.reset()


def test_no_token_or_unknown_token_is_unauthenticated(pki, tls_server, monkeypatch):
    _, port = tls_server
    monkeypatch.delenv("GENMOS_TOKEN", raising=False)
    monkeypatch.delenv("GENMOS_TOKEN_FILE", raising=False)
    with _client(pki, port) as anon, _client(pki, port, "bad") as bad:
        for c, match in ((anon, "no token"), (bad, "unknown token")):
            for call in _every_rpc(c, "robot-a"):
                with pytest.raises(CE.UnauthenticatedError, match=match):
                    call()
        # health stays open, without a token
        health = health_pb2_grpc.HealthStub(anon.channel)
        assert health.Check(health_pb2.HealthCheckRequest(service=""), timeout=10).status == \
            health_pb2.HealthCheckResponse.SERVING


def test_token_from_environment_and_see_all_reset(pki, tls_server, monkeypatch):
    srv, port = tls_server
    srv.registry.reset()
    monkeypatch.delenv("GENMOS_TOKEN_FILE", raising=False)
    monkeypatch.setenv("GENMOS_TOKEN", TOKEN_A)
    with _client(pki, port) as a:
        assert a.create_agent("robot-a", SMALL_YAML) == ["cup", "book"]
        with pytest.raises(CE.PermissionDeniedError):
            a.create_agent("robot-a2", SMALL_YAML)
    monkeypatch.delenv("GENMOS_TOKEN")
    monkeypatch.setenv("GENMOS_TOKEN_FILE", str(pki["tokens"].parent / "ops.token"))
    with _client(pki, port) as ops:
        with pytest.raises(CE.FailedPreconditionError):  # see_all reads any agent (this one has no region)
            ops.get_robot_belief("robot-a")
        assert next(iter(ops.listen_server("robot-a"))).type == "status"
        with pytest.raises(CE.PermissionDeniedError):  # ... but acts for none
            ops.update_search_region("robot-a", scene_cloud(), START)
        with pytest.raises(CE.PermissionDeniedError):
            ops.delete_agent("robot-a")
        assert ops.reset() == 1


def test_plaintext_client_cannot_talk_to_tls_server(pki, tls_server):
    _, port = tls_server
    plain = GenMOSClient(f"127.0.0.1:{port}", timeout=5, token_file=pki["token_a"], retries=0)
    with plain, pytest.raises(CE.UnavailableError):
        plain.get_robot_belief("robot-a")


def test_mutual_tls_needs_a_client_certificate(pki, tmp_path):
    settings = ServerSettings(
        port=0, tls_cert=str(pki["server_cert"]), tls_key=str(pki["server_key"]),
        tls_client_ca=str(pki["ca"]), auth_tokens=str(pki["tokens"]),
    )
    srv, port = create_server(settings)
    try:
        with _client(pki, port, "a") as no_cert, pytest.raises(CE.UnavailableError):
            no_cert.create_agent("robot-a", SMALL_YAML)
        other = make_pki(tmp_path, ca_name="someone-else")  # a certificate the server's CA did not sign
        wrong = _client(pki, port, "a", tls_cert=other["client_cert"], tls_key=other["client_key"])
        with wrong, pytest.raises(CE.UnavailableError):
            wrong.create_agent("robot-a", SMALL_YAML)
        with _client(pki, port, "a", tls_cert=pki["client_cert"], tls_key=pki["client_key"]) as ok:
            assert ok.create_agent("robot-a", SMALL_YAML) == ["cup", "book"]
    finally:
        srv.stop(0)


def _services(channel) -> set[str]:
    try:
        return set(ProtoReflectionDescriptorDatabase(channel).get_services())
    except grpc.RpcError as e:
        assert e.code() == grpc.StatusCode.UNIMPLEMENTED
        return set()


def test_reflection_off_the_loopback_only_when_asked(pki):
    creds = grpc.ssl_channel_credentials(root_certificates=pki["ca"].read_bytes())
    for asked in (False, True):
        # TLS + tokens on every interface; the test talks to it over loopback only
        srv, port = create_server(ServerSettings(
            host="0.0.0.0", port=0, tls_cert=str(pki["server_cert"]), tls_key=str(pki["server_key"]),
            auth_tokens=str(pki["tokens"]), reflection=asked,
        ))
        try:
            with grpc.secure_channel(f"localhost:{port}", creds) as ch:
                assert ("genmos.v1.GenMOS" in _services(ch)) is asked
        finally:
            srv.stop(0)


@pytest.mark.parametrize(
    "text, match",
    [
        ("tokens: [{name: a, token: short, robots: [a]}]", ">= 16"),
        ("tokens: [{name: a, token: 0123456789abcdefgh, robots: ['bad id']}]", "robots entry"),
        ("tokens: [{name: a, sha256: abc, robots: [a]}]", "64 hex"),
        ("tokens: [{name: a, token: 0123456789abcdefgh, robots: [a], admin: true}]", "unknown keys"),
        ("tokens: [{name: a, token: 0123456789abcdefgh, sha256: " + "0" * 64 + "}]", "exactly one"),
        ("tokens: []", "no token"),
        ("- a list", "one key"),
    ],
)
def test_bad_token_file_names_the_problem(tmp_path, text, match):
    path = tmp_path / "tokens.yaml"
    path.write_text(text)
    with pytest.raises(InvalidInputError, match=match):
        TokenTable.load(path)
