"""A fake Viam machine: arm, camera, gripper, vision (and motion) served by the SDK's own
``viam.rpc.server.Server`` on 127.0.0.1 (run as a script; it prints ``LISTENING host:port``).

Its world (the arm's base frame, metres, z up): the arm's own table top (z = 0), a far table
(a box) and a target (a red cup) on it. The arm's end pose follows ``move_to_position``
within a reach limit (a farther pose is refused with an error, as a real arm's planner
does); the camera sees the scene points inside its frustum (PCD in the camera frame, in
metres, ``x y z rgb`` binary, as the RDK writes); the vision service reports the cup's COCO
class when the cup is in view (and "dining table", no target, when the far table is). Every
command is appended to a JSON-lines log. The fake's pose math is its own (explicit
Rz Ry Rz matrices), independent of the client's (Viam's Rust spatialmath).

With ``api_key`` it serves Viam's auth service (``proto.rpc.v1.AuthService/Authenticate``)
over TLS (the SDK sends an API key only over TLS on a direct dial) and refuses every other
call without the bearer token it issued.
"""

from __future__ import annotations

import asyncio
import datetime
import os
import socket
import ssl
import struct
from pathlib import Path

import numpy as np
from grpclib import GRPCError, Status
from grpclib.events import RecvRequest, listen
from viam.components.arm import Arm, JointPositions, KinematicsFileFormat, Pose
from viam.components.camera import Camera
from viam.components.gripper import Gripper
from viam.media.video import CameraMimeType, NamedImage
from viam.proto.common import PoseInFrame, ResponseMetadata
from viam.proto.rpc.auth import AuthenticateResponse, AuthServiceBase
from viam.proto.service.vision import Detection as VisionDetection
from viam.rpc.server import Server
from viam.services.motion import Motion
from viam.services.vision import Vision

TARGET = np.array([0.95, 0.25, 0.36])      # the cup, on the far table, out of the start view
TARGET_SIZE = 0.1
FOV_DEG, NEAR, FAR = 60.0, 0.1, 1.2
REACH_M = 0.85
FAR_TABLE_CENTER = np.array([0.95, 0.0, 0.3])


# --- the fake's own pose math ----------------------------------------------------------------
def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def viam_to_matrix(p) -> np.ndarray:
    """Viam Pose (mm, orientation vector, degrees) -> 4x4 (m): R = Rz(lon) Ry(lat) Rz(theta)."""
    v = np.array([p.o_x, p.o_y, p.o_z], dtype=float)
    v = v / np.linalg.norm(v) if np.linalg.norm(v) > 0 else np.array([0.0, 0.0, 1.0])
    lat = np.arccos(np.clip(v[2], -1, 1))
    lon = np.arctan2(v[1], v[0]) if 1 - abs(v[2]) > 1e-9 else 0.0
    m = np.eye(4)
    m[:3, :3] = rot_z(lon) @ rot_y(lat) @ rot_z(np.radians(p.theta))
    m[:3, 3] = np.array([p.x, p.y, p.z]) / 1000.0
    return m


def matrix_to_viam(m: np.ndarray) -> Pose:
    z = m[:3, 2]
    lat = np.arccos(np.clip(z[2], -1, 1))
    lon = np.arctan2(z[1], z[0]) if 1 - abs(z[2]) > 1e-9 else 0.0
    rest = (rot_z(lon) @ rot_y(lat)).T @ m[:3, :3]
    theta = np.degrees(np.arctan2(rest[1, 0], rest[0, 0]))
    x, y, zz = m[:3, 3] * 1000.0
    return Pose(x=x, y=y, z=zz, o_x=z[0], o_y=z[1], o_z=z[2], theta=theta)


def scene_points(rng=None) -> np.ndarray:
    rng = rng or np.random.default_rng(7)
    top = rng.uniform([-0.3, -0.8, -0.01], [1.3, 0.8, 0.0], (3000, 3))          # the arm's table
    far = rng.uniform([0.7, -0.4, 0.0], [1.2, 0.4, 0.3], (2000, 3))             # the far table (box)
    cup = TARGET + rng.uniform(-TARGET_SIZE / 2, TARGET_SIZE / 2, (200, 3))
    return np.concatenate([top, far, cup])


def pcd_binary(points: np.ndarray) -> bytes:
    n = len(points)
    header = (f"VERSION .7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F I\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\n"
              f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n").encode()
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<i4")])
    rec["x"], rec["y"], rec["z"], rec["rgb"] = points[:, 0], points[:, 1], points[:, 2], 255 << 16
    return header + rec.tobytes()


class World:
    """Shared state of the fake machine; ``optical_in_ee`` is where its camera is mounted (4x4)."""

    def __init__(self, optical_in_ee: np.ndarray, start_ee: np.ndarray, log_path: Path):
        self.log_path = log_path
        self.optical_in_ee = optical_in_ee
        self.ee = start_ee.copy()            # base_tform_ee, metres
        self.joints = [0.0, -90.0, 90.0, -90.0, -90.0, 0.0]
        self.points = scene_points()
        self.refuse_moves: set[int] = set()  # move indices (0-based) the arm refuses
        self.drop_on_move: int | None = None  # move index on which the machine goes away
        self.extra_labels: list[str] = []    # classes always reported (unknown to the client)
        self.hang_moves = False              # move_to_position never answers
        self.moves = 0

    def record(self, command: str, detail=None) -> None:
        """Append one command to the JSON-lines log (flushed: the test reads it while we run)."""
        import json

        with open(self.log_path, "a") as f:
            f.write(json.dumps({"cmd": command, "detail": detail}) + "\n")

    def optical(self) -> np.ndarray:
        return self.ee @ self.optical_in_ee

    def in_view(self, pts: np.ndarray) -> np.ndarray:
        m = self.optical()
        local = (pts - m[:3, 3]) @ m[:3, :3]           # optical frame: z forward
        half = np.tan(np.radians(FOV_DEG / 2))
        z = local[:, 2]
        return (z >= NEAR) & (z <= FAR) & (np.abs(local[:, 0]) <= z * half) & (np.abs(local[:, 1]) <= z * half)

    def move(self, target: np.ndarray, how: str) -> None:
        i = self.moves
        self.moves += 1
        self.record(how, target[:3, 3].round(4).tolist())
        if self.drop_on_move is not None and i >= self.drop_on_move:
            self.record("dropped")
            os._exit(0)  # the machine goes away mid-call: no answer, every connection closes
        if i in self.refuse_moves:
            raise ValueError("motion planning failed: no IK solution for this pose")
        dist = float(np.linalg.norm(target[:3, 3]))
        if dist > REACH_M:
            raise ValueError(f"pose is out of reach: {dist:.3f} m from the base, limit {REACH_M} m")
        self.ee = target


class FakeArm(Arm):
    def __init__(self, name, world: World):
        super().__init__(name)
        self.world = world

    async def get_end_position(self, *, extra=None, timeout=None, **kwargs):
        return matrix_to_viam(self.world.ee)

    async def move_to_position(self, pose, *, extra=None, timeout=None, **kwargs):
        if self.world.hang_moves:
            self.world.record("hanging")
            await asyncio.sleep(3600)   # a machine that never answers
        self.world.move(viam_to_matrix(pose), "move_to_position")

    async def move_to_joint_positions(self, positions, *, extra=None, timeout=None, **kwargs):
        new = list(positions.values)
        delta = new[5] - self.world.joints[5]   # only the wrist joint is modelled: a turn about ee z
        self.world.record("move_to_joint_positions", new)
        rz = np.eye(4)
        rz[:3, :3] = rot_z(np.radians(delta))
        self.world.ee = self.world.ee @ rz
        self.world.joints = new

    async def move_through_joint_positions(self, *args, **kwargs):
        raise NotImplementedError("move_through_joint_positions")

    async def move_through_joint_positions_streamed(self, *args, **kwargs):
        raise NotImplementedError("move_through_joint_positions_streamed")

    async def get_joint_positions(self, *, extra=None, timeout=None, **kwargs):
        return JointPositions(values=list(self.world.joints))

    async def stop(self, *, extra=None, timeout=None, **kwargs):
        self.world.record("arm_stop", None)

    async def is_moving(self):
        return False

    async def get_kinematics(self, *, extra=None, timeout=None, **kwargs):
        return KinematicsFileFormat.KINEMATICS_FILE_FORMAT_SVA, b"", {}

    async def get_3d_models(self, *, extra=None, timeout=None, **kwargs):
        return {}

    async def set_manual_mode(self, *args, **kwargs):
        raise NotImplementedError("set_manual_mode")

    async def get_manual_mode(self, *args, **kwargs):
        return False

    async def get_properties(self, *args, **kwargs):
        raise NotImplementedError("get_properties")

    async def get_geometries(self, *, extra=None, timeout=None):
        return []


class FakeCamera(Camera):
    def __init__(self, name, world: World):
        super().__init__(name)
        self.world = world

    async def get_point_cloud(self, *, extra=None, timeout=None, **kwargs):
        w = self.world
        pts = w.points[w.in_view(w.points)]
        m = w.optical()
        local = (pts - m[:3, 3]) @ m[:3, :3]
        w.record("get_point_cloud", len(local))
        return pcd_binary(local), CameraMimeType.PCD

    async def get_images(self, *, filter_source_names=None, extra=None, timeout=None, **kwargs):
        h, w = 4, 6
        rgba = b"RGBA" + struct.pack(">II", w, h) + bytes(np.full((h, w, 4), [200, 30, 30, 255], np.uint8).tobytes())
        depth = (b"DEPTHMAP" + struct.pack(">QQ", w, h)
                 + np.arange(h * w, dtype=">u2").reshape(h, w).tobytes())
        images = [NamedImage("color", rgba, CameraMimeType.VIAM_RGBA),
                  NamedImage("depth", depth, CameraMimeType.VIAM_RAW_DEPTH)]
        if filter_source_names:
            images = [i for i in images if i.name in filter_source_names]
        return images, ResponseMetadata()

    async def get_properties(self, *, timeout=None, **kwargs):
        return Camera.Properties(supports_pcd=True)

    async def get_geometries(self, *, extra=None, timeout=None):
        return []


class FakeGripper(Gripper):
    def __init__(self, name, world: World):
        super().__init__(name)
        self.world = world

    async def open(self, *, extra=None, timeout=None, **kwargs):
        self.world.record("gripper_open", None)

    async def grab(self, *, extra=None, timeout=None, **kwargs):
        self.world.record("gripper_grab", None)
        return False

    async def stop(self, *, extra=None, timeout=None, **kwargs):
        self.world.record("gripper_stop", None)

    async def is_holding_something(self, *, extra=None, timeout=None, **kwargs):
        return Gripper.HoldingStatus(is_holding_something=False)

    async def is_moving(self):
        return False

    async def get_kinematics(self, *, extra=None, timeout=None, **kwargs):
        return KinematicsFileFormat.KINEMATICS_FILE_FORMAT_SVA, b"", {}

    async def get_current_inputs(self, *args, **kwargs):
        return []

    async def go_to_inputs(self, *args, **kwargs):
        raise NotImplementedError("go_to_inputs")

    async def get_geometries(self, *, extra=None, timeout=None):
        return []


class FakeVision(Vision):
    def __init__(self, name, world: World, camera_name: str):
        super().__init__(name)
        self.world, self.camera_name = world, camera_name

    async def get_detections_from_camera(self, camera_name, *, extra=None, timeout=None):
        if camera_name != self.camera_name:
            raise ValueError(f"no camera named {camera_name!r}")
        out = [VisionDetection(x_min=0, y_min=0, x_max=10, y_max=10, confidence=0.8, class_name=c)
               for c in self.world.extra_labels]
        if self.world.in_view(FAR_TABLE_CENTER[None])[0]:   # a COCO class that is no search target
            out.append(VisionDetection(x_min=0, y_min=90, x_max=300, y_max=240, confidence=0.7,
                                       class_name="dining table"))
        if self.world.in_view(TARGET[None])[0]:
            out.append(VisionDetection(x_min=100, y_min=80, x_max=160, y_max=150, confidence=0.9, class_name="cup"))
        self.world.record("get_detections", [d.class_name for d in out])
        return out

    async def get_detections(self, *args, **kwargs):
        raise NotImplementedError("get_detections")

    async def capture_all_from_camera(self, *args, **kwargs):
        raise NotImplementedError("capture_all_from_camera")

    async def get_classifications(self, *args, **kwargs):
        raise NotImplementedError("get_classifications")

    async def get_classifications_from_camera(self, *args, **kwargs):
        raise NotImplementedError("get_classifications_from_camera")

    async def get_detections_3d(self, *args, **kwargs):
        raise NotImplementedError("get_detections_3d")

    async def get_object_point_clouds(self, *args, **kwargs):
        raise NotImplementedError("get_object_point_clouds")

    async def get_properties(self, *args, **kwargs):
        return Vision.Properties(classifications_supported=False, detections_supported=True,
                                 object_point_clouds_supported=False)


class FakeMotion(Motion):
    """The motion service: moves the arm's end effector; the world frame is the arm's base."""

    def __init__(self, name, world: World):
        super().__init__(name)
        self.world = world

    async def move(self, component_name, destination, world_state=None, constraints=None, *, extra=None, timeout=None):
        self.world.move(viam_to_matrix(destination.pose), f"motion_move:{component_name}:{destination.reference_frame}")
        return True

    async def get_pose(self, component_name, destination_frame, supplemental_transforms=None, *, extra=None,
                       timeout=None):
        return PoseInFrame(reference_frame=destination_frame, pose=matrix_to_viam(self.world.ee))

    async def move_on_globe(self, *args, **kwargs):
        raise NotImplementedError("move_on_globe")

    async def move_on_map(self, *args, **kwargs):
        raise NotImplementedError("move_on_map")

    async def stop_plan(self, *args, **kwargs):
        self.world.record("motion_stop_plan", None)

    async def get_plan(self, *args, **kwargs):
        raise NotImplementedError("get_plan")

    async def list_plan_statuses(self, *args, **kwargs):
        raise NotImplementedError("list_plan_statuses")


def self_signed_tls(directory: Path) -> ssl.SSLContext:
    """A server TLS context with a fresh self-signed certificate for 127.0.0.1 / localhost."""
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "localhost")])
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
            .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False)
            .sign(key, hashes.SHA256()))
    cert_file, key_file = directory / "fake-viam.crt", directory / "fake-viam.key"
    cert_file.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_file.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.load_cert_chain(str(cert_file), str(key_file))
    ctx.set_alpn_protocols(["h2"])
    return ctx


def serve(world: World, names: dict, api_key=None, api_key_id=None, tls_dir: Path | None = None) -> None:
    """Serve the fake resources on 127.0.0.1 (a free port) until killed; prints ``LISTENING host:port``."""
    token = "fake-access-token"

    class Auth(AuthServiceBase):
        async def Authenticate(self, stream):
            req = await stream.recv_message()
            world.record("authenticate", req.entity)
            if (req.credentials.type, req.credentials.payload, req.entity) != ("api-key", api_key, api_key_id):
                raise GRPCError(Status.UNAUTHENTICATED, "invalid API key or API key id")
            await stream.send_message(AuthenticateResponse(access_token=token))

    async def main():
        resources = [FakeArm(names["arm"], world), FakeCamera(names["camera"], world),
                     FakeGripper(names["gripper"], world), FakeVision(names["vision"], world, names["camera"]),
                     FakeMotion(names["motion"], world)]
        server = Server(resources)
        grpc_server = server._server  # the SDK's grpclib server (it has no public accessor)
        ssl_ctx = None
        if api_key:
            ssl_ctx = self_signed_tls(tls_dir)
            grpc_server._mapping.update(Auth().__mapping__())  # Viam's auth service beside the resources

            async def check_token(event: RecvRequest):
                if event.method_name.endswith("/Authenticate"):
                    return
                if event.metadata.get("authorization") != f"Bearer {token}":
                    world.record("refused_unauthenticated", event.method_name)
                    raise GRPCError(Status.UNAUTHENTICATED, "missing or wrong access token")

            listen(grpc_server, RecvRequest, check_token)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        await grpc_server.start(sock=sock, ssl=ssl_ctx)
        print(f"LISTENING 127.0.0.1:{sock.getsockname()[1]}", flush=True)
        await grpc_server.wait_closed()

    asyncio.run(main())


def main(argv=None) -> None:
    import argparse
    import json
    import os

    p = argparse.ArgumentParser(description="fake Viam machine for the genmos-ur5e tests")
    p.add_argument("--log", required=True, type=Path, help="JSON-lines file of every command")
    p.add_argument("--world", required=True, help="JSON: mount (4x4), start_ee (4x4), refuse_moves, "
                                                  "drop_on_move, extra_labels, names")
    p.add_argument("--tls-dir", type=Path, default=None)
    args = p.parse_args(argv)
    spec = json.loads(args.world)
    world = World(np.array(spec["mount"]), np.array(spec["start_ee"]), args.log)
    world.refuse_moves = set(spec.get("refuse_moves", []))
    world.drop_on_move = spec.get("drop_on_move")
    world.extra_labels = list(spec.get("extra_labels", []))
    world.hang_moves = bool(spec.get("hang_moves", False))
    names = {"arm": "arm-1", "camera": "camera-1", "gripper": "gripper-1", "vision": "vision-1",
             "motion": "builtin", **spec.get("names", {})}
    serve(world, names, os.environ.get("FAKE_VIAM_API_KEY"), os.environ.get("FAKE_VIAM_API_KEY_ID"), args.tls_dir)


if __name__ == "__main__":
    main()
