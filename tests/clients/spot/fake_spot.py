"""A fake Spot (with arm) on 127.0.0.1 that speaks the real bosdyn API over TLS.

It serves the services the GenMOS Spot client uses with the SDK's own generated
servicers (``bosdyn.api.*_service_pb2_grpc``): robot-id, auth, directory,
time-sync, lease, robot-state, image, robot-command, power and the network
compute bridge. The TLS certificate is a leaf with the SAN ``*.spot.robot``
signed by a test CA made here with ``cryptography``; the SDK overrides the TLS
target name with each service's authority (``auth.spot.robot``, ...), so the
real ``bosdyn-client`` connects with ``create_standard_sdk(..., cert_resource_glob=CA)``
and ``robot.update_secure_channel_port(port)``.

The world is a few axis-aligned boxes (floor, tables, a target) in the vision
frame (ground z = 0). Depth and color images are rendered by vectorized ray
casting from the current camera poses; the body and hand follow the commanded
SE2 trajectory and Cartesian hand goal (instantly; the first feedback poll says
"in progress"). The network compute bridge reports the target's 2D box when
enough of its pixels are visible from the hand camera.
"""

from __future__ import annotations

import datetime
import threading
import time
from concurrent import futures
from dataclasses import dataclass, field
from pathlib import Path

import grpc
import numpy as np
from bosdyn.api import (
    arm_command_pb2,
    auth_pb2,
    auth_service_pb2_grpc,
    basic_command_pb2,
    directory_pb2,
    directory_service_pb2_grpc,
    geometry_pb2,
    gripper_command_pb2,
    header_pb2,
    image_pb2,
    image_service_pb2_grpc,
    lease_pb2,
    lease_service_pb2_grpc,
    network_compute_bridge_pb2,
    network_compute_bridge_service_pb2_grpc,
    power_pb2,
    power_service_pb2_grpc,
    robot_command_pb2,
    robot_command_service_pb2_grpc,
    robot_id_pb2,
    robot_id_service_pb2_grpc,
    robot_state_pb2,
    robot_state_service_pb2_grpc,
    time_sync_pb2,
    time_sync_service_pb2_grpc,
    world_object_pb2,
)
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from google.protobuf import wrappers_pb2

from genmos.client.geometry import (
    OPTICAL_R_CAMERA,
    matrix_to_quat,
    quat_from_yaw_pitch,
    quat_to_matrix,
)

USER, PASSWORD = "operator", "correct horse"
BODY_Z = 0.5  # body origin height above the ground (vision z = 0)
SHOULDER = np.array([0.29, 0.0, 0.22])  # arm base in the body frame
HAND_SENSOR = "hand_color_image_sensor"
HAND_SENSOR_OFFSET = np.array([0.02, 0.0, 0.03])  # optical center in the hand frame
W, H = 64, 48
BODY_W, BODY_H = 32, 24
HFOV_DEG = 60.0


# --- TLS ------------------------------------------------------------------------------------
def make_certs(directory: Path) -> tuple[Path, bytes, bytes]:
    """A test CA and a ``*.spot.robot`` leaf it signs: (CA PEM path, leaf key PEM, leaf cert PEM)."""
    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "GenMOS fake Spot test CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    leaf = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "api.spot.robot")]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("*.spot.robot")]), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(ca_key, hashes.SHA256()))
    ca_path = directory / "fake-spot-ca.pem"
    ca_path.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    key_pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    return ca_path, key_pem, leaf.public_bytes(serialization.Encoding.PEM)


# --- geometry -------------------------------------------------------------------------------
def tform(rot: np.ndarray, pos) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, pos
    return m


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_proto(m: np.ndarray) -> geometry_pb2.SE3Pose:
    x, y, z, w = matrix_to_quat(m[:3, :3])
    return geometry_pb2.SE3Pose(position=geometry_pb2.Vec3(x=m[0, 3], y=m[1, 3], z=m[2, 3]),
                                rotation=geometry_pb2.Quaternion(w=w, x=x, y=y, z=z))


def from_proto(p: geometry_pb2.SE3Pose) -> np.ndarray:
    q = np.array([p.rotation.x, p.rotation.y, p.rotation.z, p.rotation.w])
    return tform(quat_to_matrix(q / np.linalg.norm(q)), [p.position.x, p.position.y, p.position.z])


def camera_rot(yaw: float, pitch: float) -> np.ndarray:
    """Rotation of an optical sensor whose GenMOS camera (x forward) has this yaw / pitch (down +)."""
    return quat_to_matrix(quat_from_yaw_pitch(yaw, pitch)) @ OPTICAL_R_CAMERA.T


@dataclass(frozen=True)
class Box:
    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    color: tuple[int, int, int]


@dataclass
class World:
    boxes: list[Box]
    target: str  # the box name the bridge detects
    label: str  # the model's label for it


def default_world() -> World:
    """Floor, two tables and a 0.16 m target on the second table (left of the start view)."""
    return World(
        boxes=[
            Box("floor", (-6, -6, -0.1), (6, 6, 0.0), (90, 90, 90)),
            Box("table_a", (1.2, -0.6, 0.0), (1.8, 0.3, 0.7), (150, 110, 60)),
            Box("table_b", (-0.4, 1.3, 0.0), (0.5, 1.9, 0.6), (150, 110, 60)),
            Box("cat", (0.0, 1.5, 0.6), (0.16, 1.66, 0.76), (250, 200, 40)),
        ],
        target="cat", label="toy_cat")


def raycast(origin: np.ndarray, dirs: np.ndarray, world: World) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameter t of the first hit (inf = none) and the hit box index (-1 = none) per ray."""
    lo = np.array([b.lo for b in world.boxes], dtype=float)
    hi = np.array([b.hi for b in world.boxes], dtype=float)
    d = np.where(np.abs(dirs) < 1e-12, 1e-12, dirs)
    inv = 1.0 / d
    t1 = (lo[None] - origin) * inv[:, None]
    t2 = (hi[None] - origin) * inv[:, None]
    tn, tf = np.minimum(t1, t2).max(axis=2), np.maximum(t1, t2).min(axis=2)
    t = np.where((tf >= tn) & (tn > 1e-6), tn, np.inf)
    idx = np.argmin(t, axis=1)
    best = t[np.arange(len(t)), idx]
    return best, np.where(np.isfinite(best), idx, -1)


def render(world_tform_sensor: np.ndarray, fx: float, cx: float, cy: float, cols: int, rows: int, world: World):
    """(rows, cols) optical-z depth (inf = no hit) and box ids of a pinhole camera at that pose."""
    v, u = np.mgrid[0:rows, 0:cols]
    rays = np.stack([(u - cx) / fx, (v - cy) / fx, np.ones_like(u, dtype=float)], axis=-1).reshape(-1, 3)
    dirs = rays @ world_tform_sensor[:3, :3].T
    t, ids = raycast(world_tform_sensor[:3, 3], dirs, world)
    return t.reshape(rows, cols), ids.reshape(rows, cols)  # rays have unit optical z: t is the depth


# --- the fake robot ---------------------------------------------------------------------------
@dataclass
class FakeSpotState:
    """Everything the fake robot knows and records."""

    world: World = field(default_factory=default_world)
    body: list = field(default_factory=lambda: [0.0, 0.0, 0.0])  # x, y, yaw in vision
    hand: np.ndarray = None  # world_tform_hand 4x4
    powered: bool = False
    lease_epoch: str = "fake-epoch"
    lease_holder: str = ""
    token: str = ""
    commands: list = field(default_factory=list)  # kinds, in order
    stops: int = 0
    gripper: list = field(default_factory=list)  # "open" / "close"
    hand_path: list = field(default_factory=list)  # hand positions reached by arm moves
    fail_arm_moves: int = 0  # the next N arm moves stall (the hand stays)
    refuse_moves: int = 0  # the next N move commands are refused (behavior fault)
    drop_after_moves: int | None = None  # the server goes down on this move command
    unknown_frame: bool = False  # the bridge reports its box in a frame missing from the snapshot
    arm_reach: float = 1.0
    moves: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self):
        if self.hand is None:
            # the hand 0.75 m ahead of the body, 0.3 m up, looking 15 deg down (hand axes: x forward, z up)
            self.hand = self.world_tform_body() @ tform(quat_to_matrix(quat_from_yaw_pitch(0.0, np.radians(15))),
                                                        [0.75, 0.0, 0.3])

    def world_tform_body(self) -> np.ndarray:
        x, y, yaw = self.body
        return tform(rot_z(yaw), [x, y, BODY_Z])

    def hand_tform_sensor(self) -> np.ndarray:
        return tform(OPTICAL_R_CAMERA.T, HAND_SENSOR_OFFSET)

    def body_cameras(self) -> dict[str, np.ndarray]:
        """body_tform_sensor of the five body depth cameras (yaw offset, 25 deg down)."""
        cams = {"frontleft": (0.2, [0.42, 0.04, 0.0]), "frontright": (-0.2, [0.42, -0.04, 0.0]),
                "left": (np.pi / 2, [-0.1, 0.11, 0.0]), "right": (-np.pi / 2, [-0.1, -0.11, 0.0]),
                "back": (np.pi, [-0.42, 0.0, 0.0])}
        return {name: tform(camera_rot(yaw, np.radians(25)), pos) for name, (yaw, pos) in cams.items()}

    def snapshot(self, with_sensors: bool) -> geometry_pb2.FrameTreeSnapshot:
        """Rooted at ``body`` like the robot's: vision, odom, hand (and the image sensors) hang off it."""
        wb = self.world_tform_body()
        bw = np.linalg.inv(wb)
        edges = {"body": ("", np.eye(4)), "vision": ("body", bw), "odom": ("body", bw),
                 "hand": ("body", bw @ self.hand)}
        if with_sensors:
            edges[HAND_SENSOR] = ("hand", self.hand_tform_sensor())
            for name, m in self.body_cameras().items():
                edges[name] = ("body", m)
        snap = geometry_pb2.FrameTreeSnapshot()
        for child, (parent, m) in edges.items():
            snap.child_to_parent_edge_map[child].CopyFrom(
                geometry_pb2.FrameTreeSnapshot.ParentEdge(parent_frame_name=parent, parent_tform_child=to_proto(m)))
        return snap

    def world_tform_hand_sensor(self) -> np.ndarray:
        return self.hand @ self.hand_tform_sensor()


def _stamp(ts, t=None):
    ts.FromNanoseconds(int((time.time() if t is None else t) * 1e9))


def _header(request, response):
    response.header.request_header.CopyFrom(request.header)
    _stamp(response.header.request_received_timestamp)
    _stamp(response.header.response_timestamp)
    response.header.error.code = header_pb2.CommonError.CODE_OK
    return response


SERVICES = [  # name, type, authority (as a real robot's directory lists them)
    ("robot-id", "bosdyn.api.RobotIdService", "id.spot.robot"),
    ("auth", "bosdyn.api.AuthService", "auth.spot.robot"),
    ("directory", "bosdyn.api.DirectoryService", "api.spot.robot"),
    ("time-sync", "bosdyn.api.TimeSyncService", "api.spot.robot"),
    ("lease", "bosdyn.api.LeaseService", "api.spot.robot"),
    ("robot-state", "bosdyn.api.RobotStateService", "api.spot.robot"),
    ("image", "bosdyn.api.ImageService", "api.spot.robot"),
    ("robot-command", "bosdyn.api.RobotCommandService", "command.spot.robot"),
    ("power", "bosdyn.api.PowerService", "power.spot.robot"),
    ("network-compute-bridge", "bosdyn.api.NetworkComputeBridge", "network-compute-bridge.spot.robot"),
]
NCB_SERVICE, NCB_MODEL = "fake-yolo", "genmos-objects"


class _TokenCheck(grpc.ServerInterceptor):
    """Every service but robot-id and auth needs the ``authorization: Bearer <token>`` metadata."""

    def __init__(self, state: FakeSpotState):
        self.state = state

    def intercept_service(self, continuation, details):
        if details.method.startswith(("/bosdyn.api.RobotIdService/", "/bosdyn.api.AuthService/")):
            return continuation(details)
        md = dict(details.invocation_metadata or ())
        if self.state.token and md.get("authorization") == f"Bearer {self.state.token}":
            return continuation(details)

        def deny(request, context):
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing or wrong user token")

        return grpc.unary_unary_rpc_method_handler(deny)


class RobotId(robot_id_service_pb2_grpc.RobotIdServiceServicer):
    def GetRobotId(self, request, context):
        rid = robot_id_pb2.RobotId(serial_number="fake-spot-0001", species="spot", version="5.2.0",
                                   nickname="fake-spot")
        return _header(request, robot_id_pb2.RobotIdResponse(robot_id=rid))


class Auth(auth_service_pb2_grpc.AuthServiceServicer):
    def __init__(self, state):
        self.state = state

    def GetAuthToken(self, request, context):
        resp = auth_pb2.GetAuthTokenResponse()
        ok = (request.username == USER and request.password == PASSWORD) or (
            request.token and request.token == self.state.token)
        if ok:
            self.state.token = self.state.token or "fake-token-1"
            resp.status, resp.token = auth_pb2.GetAuthTokenResponse.STATUS_OK, self.state.token
        else:
            resp.status = auth_pb2.GetAuthTokenResponse.STATUS_INVALID_LOGIN
        return _header(request, resp)


class Directory(directory_service_pb2_grpc.DirectoryServiceServicer):
    def _entries(self):
        return [directory_pb2.ServiceEntry(name=n, type=t, authority=a) for n, t, a in SERVICES]

    def ListServiceEntries(self, request, context):
        return _header(request, directory_pb2.ListServiceEntriesResponse(service_entries=self._entries()))

    def GetServiceEntry(self, request, context):
        resp = directory_pb2.GetServiceEntryResponse()
        for e in self._entries():
            if e.name == request.service_name:
                resp.service_entry.CopyFrom(e)
                resp.status = directory_pb2.GetServiceEntryResponse.STATUS_OK
                return _header(request, resp)
        resp.status = directory_pb2.GetServiceEntryResponse.STATUS_NONEXISTENT_SERVICE
        return _header(request, resp)


class TimeSync(time_sync_service_pb2_grpc.TimeSyncServiceServicer):
    def TimeSyncUpdate(self, request, context):
        resp = time_sync_pb2.TimeSyncUpdateResponse(clock_identifier="fake-spot-clock")
        resp.state.status = time_sync_pb2.TimeSyncState.STATUS_OK
        resp.state.best_estimate.round_trip_time.FromNanoseconds(100_000)
        resp.state.best_estimate.clock_skew.FromNanoseconds(0)
        _stamp(resp.state.measurement_time)
        return _header(request, resp)


class Lease(lease_service_pb2_grpc.LeaseServiceServicer):
    def __init__(self, state):
        self.state = state
        self.seq = 0

    def _lease(self, request):
        self.seq += 1
        return lease_pb2.Lease(resource=request.resource or "body", epoch=self.state.lease_epoch,
                               sequence=[self.seq], client_names=[request.header.client_name])

    def TakeLease(self, request, context):
        resp = lease_pb2.TakeLeaseResponse(status=lease_pb2.TakeLeaseResponse.STATUS_OK, lease=self._lease(request))
        self.state.lease_holder = request.header.client_name
        return _header(request, resp)

    def AcquireLease(self, request, context):
        resp = lease_pb2.AcquireLeaseResponse(status=lease_pb2.AcquireLeaseResponse.STATUS_OK,
                                              lease=self._lease(request))
        return _header(request, resp)

    def RetainLease(self, request, context):
        resp = lease_pb2.RetainLeaseResponse()
        resp.lease_use_result.status = lease_pb2.LeaseUseResult.STATUS_OK
        resp.lease_use_result.attempted_lease.CopyFrom(request.lease)
        return _header(request, resp)

    def ReturnLease(self, request, context):
        self.state.lease_holder = ""
        return _header(request, lease_pb2.ReturnLeaseResponse(status=lease_pb2.ReturnLeaseResponse.STATUS_OK))

    def ListLeases(self, request, context):
        return _header(request, lease_pb2.ListLeasesResponse())


class RobotState(robot_state_service_pb2_grpc.RobotStateServiceServicer):
    def __init__(self, state):
        self.state = state

    def GetRobotState(self, request, context):
        st = self.state
        with st.lock:
            rs = robot_state_pb2.RobotState()
            rs.power_state.motor_power_state = (robot_state_pb2.PowerState.STATE_ON if st.powered
                                                else robot_state_pb2.PowerState.STATE_OFF)
            rs.kinematic_state.transforms_snapshot.CopyFrom(st.snapshot(with_sensors=False))
            _stamp(rs.kinematic_state.acquisition_timestamp)
        return _header(request, robot_state_pb2.RobotStateResponse(robot_state=rs))


class Images(image_service_pb2_grpc.ImageServiceServicer):
    """Hand color (RGB) + registered depth, and five body depth cameras, rendered from the world."""

    def __init__(self, state):
        self.state = state

    def sources(self) -> dict[str, tuple]:
        """name -> (sensor frame, image type, cols, rows)."""
        out = {"hand_color_image": (HAND_SENSOR, "visual", W, H),
               "hand_depth_in_hand_color_frame": (HAND_SENSOR, "depth", W, H)}
        for cam in self.state.body_cameras():
            out[f"{cam}_depth"] = (cam, "depth", BODY_W, BODY_H)
        return out

    @staticmethod
    def source_proto(name: str, info) -> image_pb2.ImageSource:
        _, kind, cols, rows = info
        fx = (cols / 2) / np.tan(np.radians(HFOV_DEG / 2))
        src = image_pb2.ImageSource(name=name, cols=cols, rows=rows,
                                    image_type=image_pb2.ImageSource.IMAGE_TYPE_DEPTH if kind == "depth"
                                    else image_pb2.ImageSource.IMAGE_TYPE_VISUAL)
        if kind == "depth":
            src.depth_scale = 1000.0
        k = src.pinhole.intrinsics
        k.focal_length.x = k.focal_length.y = fx
        k.principal_point.x, k.principal_point.y = (cols - 1) / 2, (rows - 1) / 2
        return src

    def capture(self, name: str) -> tuple[image_pb2.ImageResponse, np.ndarray]:
        """The rendered ImageResponse and the box id per pixel."""
        st = self.state
        info = self.sources()[name]
        frame, kind, cols, rows = info
        src = self.source_proto(name, info)
        with st.lock:
            pose = (st.world_tform_hand_sensor() if frame == HAND_SENSOR
                    else st.world_tform_body() @ st.body_cameras()[frame])
            snap = st.snapshot(with_sensors=True)
        k = src.pinhole.intrinsics
        depth, ids = render(pose, k.focal_length.x, k.principal_point.x, k.principal_point.y, cols, rows, st.world)
        resp = image_pb2.ImageResponse(source=src, status=image_pb2.ImageResponse.STATUS_OK)
        resp.shot.frame_name_image_sensor = frame
        resp.shot.transforms_snapshot.CopyFrom(snap)
        _stamp(resp.shot.acquisition_time)
        img = resp.shot.image
        img.cols, img.rows, img.format = cols, rows, image_pb2.Image.FORMAT_RAW
        if kind == "depth":
            mm = np.where(np.isfinite(depth) & (depth < 10.0), np.rint(depth * 1000.0), 0).astype("<u2")
            img.pixel_format, img.data = image_pb2.Image.PIXEL_FORMAT_DEPTH_U16, mm.tobytes()
        else:
            palette = np.array([b.color for b in st.world.boxes] + [(0, 0, 0)], dtype=np.uint8)
            img.pixel_format, img.data = image_pb2.Image.PIXEL_FORMAT_RGB_U8, palette[ids].tobytes()
        return resp, ids

    def ListImageSources(self, request, context):
        resp = image_pb2.ListImageSourcesResponse()
        for name, info in self.sources().items():
            resp.image_sources.append(self.source_proto(name, info))
        return _header(request, resp)

    def GetImage(self, request, context):
        resp = image_pb2.GetImageResponse()
        for req in request.image_requests:
            if req.image_source_name not in self.sources():
                r = resp.image_responses.add()
                r.status = image_pb2.ImageResponse.STATUS_UNKNOWN_CAMERA
                r.source.name = req.image_source_name
                continue
            resp.image_responses.append(self.capture(req.image_source_name)[0])
        return _header(request, resp)


class Bridge(network_compute_bridge_service_pb2_grpc.NetworkComputeBridgeServicer):
    """The model 'sees' the target when at least 4 of its pixels are visible in the hand color image."""

    def __init__(self, state, images: Images):
        self.state, self.images = state, images
        self.requests = 0

    def NetworkCompute(self, request, context):
        self.requests += 1
        resp = network_compute_bridge_pb2.NetworkComputeResponse()
        srcs = request.input_data_bridge.image_sources_and_services
        if (request.server_config.service_name != NCB_SERVICE or not srcs
                or request.input_data_bridge.parameters.model_name != NCB_MODEL):
            resp.status = network_compute_bridge_pb2.NETWORK_COMPUTE_STATUS_EXTERNAL_SERVICE_NOT_FOUND
            return _header(request, resp)
        image, ids = self.images.capture(srcs[0].image_source)
        resp.status = network_compute_bridge_pb2.NETWORK_COMPUTE_STATUS_SUCCESS
        out = resp.output_images["detections"]
        out.image_response.CopyFrom(image)
        target = [b.name for b in self.state.world.boxes].index(self.state.world.target)
        vs, us = np.nonzero(ids == target)
        if len(us) >= 4:
            obj = world_object_pb2.WorldObject(name=f"obj0_label_{self.state.world.label}")
            for u, v in ((us.min(), vs.min()), (us.max(), vs.min()), (us.max(), vs.max()), (us.min(), vs.max())):
                obj.image_properties.coordinates.vertexes.add(x=float(u), y=float(v))
            obj.image_properties.camera_source = srcs[0].image_source
            obj.image_properties.frame_name_image_coordinates = (
                "mystery_camera" if self.state.unknown_frame else image.shot.frame_name_image_sensor)
            obj.transforms_snapshot.CopyFrom(image.shot.transforms_snapshot)
            obj.additional_properties.Pack(wrappers_pb2.FloatValue(value=0.9))
            out.object_in_image.append(obj)
        return _header(request, resp)

    def ListAvailableModels(self, request, context):
        resp = network_compute_bridge_pb2.ListAvailableModelsResponse(
            status=network_compute_bridge_pb2.LIST_AVAILABLE_MODELS_STATUS_SUCCESS)
        resp.models.data.add(model_name=NCB_MODEL, available_labels=[self.state.world.label])
        return _header(request, resp)


class Power(power_service_pb2_grpc.PowerServiceServicer):
    def __init__(self, state):
        self.state = state

    def PowerCommand(self, request, context):
        on = request.request == power_pb2.PowerCommandRequest.REQUEST_ON_MOTORS
        self.state.powered = on
        self.state.commands.append("power_on" if on else "power_off")
        resp = power_pb2.PowerCommandResponse(status=power_pb2.STATUS_IN_PROGRESS, power_command_id=7)
        resp.lease_use_result.status = lease_pb2.LeaseUseResult.STATUS_OK
        return _header(request, resp)

    def PowerCommandFeedback(self, request, context):
        return _header(request, power_pb2.PowerCommandFeedbackResponse(status=power_pb2.STATUS_SUCCESS))


_SE2 = basic_command_pb2.SE2TrajectoryCommand.Feedback
_ARM = arm_command_pb2.ArmCartesianCommand.Feedback
_PROC = basic_command_pb2.RobotCommandFeedbackStatus.STATUS_PROCESSING


class Command(robot_command_service_pb2_grpc.RobotCommandServiceServicer):
    """Executes stand / stop / safe power off, SE2 trajectories, Cartesian hand goals and the claw."""

    def __init__(self, state, fake: FakeSpot):
        self.state, self.fake = state, fake
        self.feedback: dict[int, tuple[robot_command_pb2.RobotCommandFeedback, list]] = {}
        self.next_id = 1

    def RobotCommand(self, request, context):
        st = self.state
        resp = robot_command_pb2.RobotCommandResponse()
        resp.lease_use_result.status = lease_pb2.LeaseUseResult.STATUS_OK
        resp.lease_use_result.attempted_lease.CopyFrom(request.lease)
        if request.lease.resource != "body" or request.lease.epoch != st.lease_epoch:
            resp.lease_use_result.status = lease_pb2.LeaseUseResult.STATUS_INVALID_LEASE
            return _header(request, resp)
        cmd = request.command
        fb = robot_command_pb2.RobotCommandFeedback()
        if cmd.HasField("full_body_command"):
            fbc = cmd.full_body_command
            if fbc.HasField("stop_request"):
                st.stops += 1
                st.commands.append("stop")
                fb.full_body_feedback.stop_feedback.SetInParent()
            elif fbc.HasField("safe_power_off_request"):
                st.powered = False
                st.commands.append("safe_power_off")
                fb.full_body_feedback.safe_power_off_feedback.status = (
                    basic_command_pb2.SafePowerOffCommand.Feedback.STATUS_POWERED_OFF)
            fb.full_body_feedback.status = _PROC
            return self._accept(request, resp, fb)
        if not st.powered:
            resp.status = robot_command_pb2.RobotCommandResponse.STATUS_NOT_POWERED_ON
            return _header(request, resp)
        sync = cmd.synchronized_command
        is_move = sync.mobility_command.HasField("se2_trajectory_request") or sync.arm_command.HasField(
            "arm_cartesian_command")
        if is_move:
            st.moves += 1
            if st.drop_after_moves is not None and st.moves >= st.drop_after_moves:
                st.drop_after_moves = None
                st.commands.append("dropped")
                threading.Thread(target=self.fake.stop, daemon=True).start()
                time.sleep(1.0)  # the connection goes down under this call
            if st.refuse_moves > 0:
                st.refuse_moves -= 1
                st.commands.append("refused")
                resp.status = robot_command_pb2.RobotCommandResponse.STATUS_BEHAVIOR_FAULT
                return _header(request, resp)
        with st.lock:
            if sync.mobility_command.HasField("stand_request"):
                st.commands.append("stand")
                fb.synchronized_feedback.mobility_command_feedback.stand_feedback.status = (
                    basic_command_pb2.StandCommand.Feedback.STATUS_IS_STANDING)
                fb.synchronized_feedback.mobility_command_feedback.status = _PROC
            if sync.mobility_command.HasField("se2_trajectory_request"):
                req = sync.mobility_command.se2_trajectory_request
                if req.se2_frame_name not in ("vision", "odom"):
                    resp.status = robot_command_pb2.RobotCommandResponse.STATUS_UNKNOWN_FRAME
                    return _header(request, resp)
                goal = req.trajectory.points[-1].pose
                st.body = [goal.position.x, goal.position.y, goal.angle]
                st.commands.append("walk")
                m = fb.synchronized_feedback.mobility_command_feedback
                m.status = _PROC
                m.se2_trajectory_feedback.status = _SE2.STATUS_AT_GOAL
                m.se2_trajectory_feedback.body_movement_status = _SE2.BODY_STATUS_SETTLED
            if sync.arm_command.HasField("arm_cartesian_command"):
                arm = sync.arm_command.arm_cartesian_command
                if arm.root_frame_name not in ("vision", "odom"):
                    resp.status = robot_command_pb2.RobotCommandResponse.STATUS_UNKNOWN_FRAME
                    return _header(request, resp)
                goal = from_proto(arm.pose_trajectory_in_task.points[-1].pose)
                shoulder = (st.world_tform_body() @ np.append(SHOULDER, 1.0))[:3]
                a = fb.synchronized_feedback.arm_command_feedback
                a.status = _PROC
                if st.fail_arm_moves > 0 or np.linalg.norm(goal[:3, 3] - shoulder) > st.arm_reach:
                    st.fail_arm_moves = max(0, st.fail_arm_moves - 1)
                    st.commands.append("arm_stalled")
                    a.arm_cartesian_feedback.status = _ARM.STATUS_TRAJECTORY_STALLED
                else:
                    st.hand = goal
                    st.hand_path.append(goal[:3, 3].copy())
                    st.commands.append("arm")
                    a.arm_cartesian_feedback.status = _ARM.STATUS_TRAJECTORY_COMPLETE
            if sync.gripper_command.HasField("claw_gripper_command"):
                angle = sync.gripper_command.claw_gripper_command.trajectory.points[-1].point
                st.gripper.append("open" if angle < -0.5 else "close")
                g = fb.synchronized_feedback.gripper_command_feedback
                g.status = _PROC
                g.claw_gripper_feedback.status = gripper_command_pb2.ClawGripperCommand.Feedback.STATUS_AT_GOAL
        return self._accept(request, resp, fb)

    def _accept(self, request, resp, fb):
        cid = self.next_id
        self.next_id += 1
        self.feedback[cid] = (fb, [0])
        resp.status, resp.robot_command_id = robot_command_pb2.RobotCommandResponse.STATUS_OK, cid
        return _header(request, resp)

    def RobotCommandFeedback(self, request, context):
        resp = robot_command_pb2.RobotCommandFeedbackResponse()
        entry = self.feedback.get(request.robot_command_id)
        if entry is None:
            resp.feedback.full_body_feedback.status = basic_command_pb2.RobotCommandFeedbackStatus.STATUS_UNKNOWN
            return _header(request, resp)
        fb, polls = entry
        polls[0] += 1
        resp.feedback.CopyFrom(fb)
        if polls[0] == 1:  # the first poll: still moving
            sf = resp.feedback.synchronized_feedback
            if sf.mobility_command_feedback.HasField("se2_trajectory_feedback"):
                sf.mobility_command_feedback.se2_trajectory_feedback.status = _SE2.STATUS_GOING_TO_GOAL
            if sf.arm_command_feedback.HasField("arm_cartesian_feedback"):
                sf.arm_command_feedback.arm_cartesian_feedback.status = _ARM.STATUS_IN_PROGRESS
        return _header(request, resp)

    def ClearBehaviorFault(self, request, context):
        return _header(request, robot_command_pb2.ClearBehaviorFaultResponse(
            status=robot_command_pb2.ClearBehaviorFaultResponse.STATUS_CLEARED))


class FakeSpot:
    """The fake robot's gRPC server (TLS) on 127.0.0.1; ``stop()`` drops it, ``start()`` serves again."""

    def __init__(self, tmp_dir: Path, state: FakeSpotState | None = None):
        self.state = state or FakeSpotState()
        self.ca_path, self._key, self._cert = make_certs(Path(tmp_dir))
        self.images = Images(self.state)
        self.bridge = Bridge(self.state, self.images)
        self.command = Command(self.state, self)
        self.port = 0
        self.server = None
        self.stopped = threading.Event()

    def start(self) -> FakeSpot:
        server = grpc.server(futures.ThreadPoolExecutor(max_workers=8), interceptors=[_TokenCheck(self.state)])
        robot_id_service_pb2_grpc.add_RobotIdServiceServicer_to_server(RobotId(), server)
        auth_service_pb2_grpc.add_AuthServiceServicer_to_server(Auth(self.state), server)
        directory_service_pb2_grpc.add_DirectoryServiceServicer_to_server(Directory(), server)
        time_sync_service_pb2_grpc.add_TimeSyncServiceServicer_to_server(TimeSync(), server)
        lease_service_pb2_grpc.add_LeaseServiceServicer_to_server(Lease(self.state), server)
        robot_state_service_pb2_grpc.add_RobotStateServiceServicer_to_server(RobotState(self.state), server)
        image_service_pb2_grpc.add_ImageServiceServicer_to_server(self.images, server)
        robot_command_service_pb2_grpc.add_RobotCommandServiceServicer_to_server(self.command, server)
        power_service_pb2_grpc.add_PowerServiceServicer_to_server(Power(self.state), server)
        network_compute_bridge_service_pb2_grpc.add_NetworkComputeBridgeServicer_to_server(self.bridge, server)
        creds = grpc.ssl_server_credentials([(self._key, self._cert)])
        self.port = server.add_secure_port(f"127.0.0.1:{self.port}", creds)
        if not self.port:
            raise RuntimeError("fake Spot could not bind its port")
        server.start()
        self.server = server
        self.stopped.clear()
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop(grace=None)
            self.server = None
        self.stopped.set()
