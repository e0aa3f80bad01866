"""The committed generated code in genmos/proto is exactly what scripts/gen_proto.py makes now."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load_gen_proto():
    spec = importlib.util.spec_from_file_location("gen_proto", ROOT / "scripts" / "gen_proto.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_code_is_current(tmp_path):
    gen = _load_gen_proto()
    gen.generate(tmp_path)
    committed = ROOT / "genmos" / "proto"
    fresh = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    have = sorted(
        p.relative_to(committed) for p in committed.rglob("*") if p.is_file() and "__pycache__" not in p.parts
    )
    assert fresh == have, "run `make proto`: generated file set differs"
    stale = [str(p) for p in fresh if (tmp_path / p).read_bytes() != (committed / p).read_bytes()]
    assert not stale, f"run `make proto`: stale generated files {stale}"


def test_every_proto_has_the_service_alone_and_enums_unspecified():
    from genmos.proto.v1 import (
        action_pb2,
        agent_pb2,
        genmos_service_pb2,
        geometry_pb2,
        observation_pb2,
    )

    svc = genmos_service_pb2.DESCRIPTOR
    assert list(svc.services_by_name) == ["GenMOS"] and not svc.message_types_by_name
    rpcs = [m.name for m in svc.services_by_name["GenMOS"].methods]
    assert rpcs == [
        "CreateAgent", "UpdateSearchRegion", "ProcessObservation", "CreatePlanner", "PlanAction",
        "ListenServer", "GetObjectBeliefs", "GetRobotBelief", "DeleteAgent", "Reset",
    ]
    for m in svc.services_by_name["GenMOS"].methods:  # one Request/Response pair per RPC
        assert m.input_type.name == f"{m.name}Request" and m.output_type.name == f"{m.name}Response"
    for mod in (action_pb2, agent_pb2, geometry_pb2, observation_pb2):
        for enum in mod.DESCRIPTOR.enum_types_by_name.values():
            prefix = "".join("_" + c if c.isupper() else c for c in enum.name).lstrip("_").upper()
            assert enum.values_by_number[0].name == f"{prefix}_UNSPECIFIED"
            assert all(v.name.startswith(prefix + "_") for v in enum.values)
