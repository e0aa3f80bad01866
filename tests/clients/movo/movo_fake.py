"""A fake MOVO behind a fake rosbridge: the rosbridge v2 JSON protocol over a real websocket.

Speaks what ``rosbridge_server`` (ROS 1) speaks to a client: ``advertise``, ``unadvertise``,
``publish``, ``subscribe`` (throttle_rate honoured), ``unsubscribe``, ``call_service`` ->
``service_response``; actionlib as plain topics (``<action>/goal``, ``/cancel`` in;
``/status`` at 5 Hz, ``/feedback``, ``/result`` out), as rosbridge relays them.

The simulated robot is MOVO's URDF chain (movo_description: base_link -> linear_joint ->
pan_joint -> tilt_joint -> kinect2 links and optical frames; published on /tf and
/tf_static the way robot_state_publisher does), independent of the client's kinematic
model: moving it with goals and reading TF back is a real round trip. Its world: a floor,
a table and a target; the Kinect cloud (XYZRGB, 32-byte points, some NaN pixels, in
``kinect2_ir_optical_frame``) holds the world points in the depth frustum; the detector
publishes a vision_msgs/Detection3DArray (noetic layout, class id 7) in
``kinect2_rgb_optical_frame`` with the target when its center is in the color frustum.
"""

from __future__ import annotations

import asyncio
import base64
import json
import math
import threading
import time

import numpy as np
from scipy.spatial.transform import Rotation
from websockets.asyncio.server import serve
from websockets.exceptions import ConnectionClosed

PI = 3.14159  # as in movo_description's xacro
TARGET_CLASS_ID = 7
MOVE_BASE, TORSO, HEAD = "/movo_move_base", "/movo/torso_controller/follow_joint_trajectory", \
    "/movo/head_controller/follow_joint_trajectory"
CMD_VEL, VOICE = "/movo/manual_override/cmd_vel", "/movo/voice/text"
TOPIC_TYPES = {
    "/tf": "tf2_msgs/TFMessage", "/tf_static": "tf2_msgs/TFMessage",
    "/kinect2/sd/points": "sensor_msgs/PointCloud2", "/genmos/detections": "vision_msgs/Detection3DArray",
    CMD_VEL: "geometry_msgs/Twist", VOICE: "std_msgs/String", "/movo/camera_pose": "geometry_msgs/PoseStamped",
    "/joint_states": "sensor_msgs/JointState",
    "/kinect2/qhd/image_color_rect": "sensor_msgs/Image", "/kinect2/qhd/image_depth_rect": "sensor_msgs/Image",
}


IMAGE_RGB = np.arange(6 * 8 * 3, dtype=np.uint8).reshape(6, 8, 3)  # the fake Kinect's color image
IMAGE_DEPTH_MM = np.arange(6 * 8, dtype=np.uint16).reshape(6, 8) * 50  # and depth (0 = no reading)


def T(xyz, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    m[:3, 3] = xyz
    return m


def Rz(a) -> np.ndarray:
    return T((0, 0, 0), (0, 0, a))


# fixed joints of movo_description (parent, child, origin)
STATIC = [
    ("base_link", "base_chassis_link", T((0, 0, 0.0762))),
    ("base_chassis_link", "linear_actuator_fixed_link", T((0, 0, 0))),
    ("linear_actuator_link", "pan_base_link", T((0.19735, 0, 0.3449888))),
    ("tilt_link", "kinect2_link", T((0.05825, -0.0105875, -0.026), (-PI / 2, 0, -PI / 2))),
    ("kinect2_link", "kinect2_ir_link", T((0.0245, -0.03325, 0.04201))),
    ("kinect2_ir_link", "kinect2_ir_optical_frame", T((0, 0, 0), (-PI / 2, 0, -PI / 2))),
    ("kinect2_ir_link", "kinect2_rgb_link", T((0, -0.06175, 0))),
    ("kinect2_rgb_link", "kinect2_rgb_optical_frame", T((0, 0, 0), (-PI / 2, 0, -PI / 2))),
]


def tf_msg(parent, child, m, stamp) -> dict:
    q = Rotation.from_matrix(m[:3, :3]).as_quat()
    return {"header": {"seq": 0, "stamp": stamp, "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": dict(zip("xyz", map(float, m[:3, 3]))),
                          "rotation": dict(zip("xyzw", map(float, q)))}}


def stamp() -> dict:
    t = time.time()
    return {"secs": int(t), "nsecs": int((t % 1) * 1e9)}


class SimMovo:
    """Robot state + world. Joint limits as the URDF: linear_joint [0, 0.472], pan/tilt +-pi/2."""

    def __init__(self, target=(1.4, -1.1, 0.85), base=(0.0, 0.0, 0.0)):
        self.base = list(base)  # x, y, yaw in map
        self.torso, self.pan, self.tilt = 0.0, 0.0, 0.0
        self.target = np.asarray(target, dtype=float)
        self.target_size = (0.15, 0.15, 0.15)
        rng = np.random.default_rng(3)
        floor = np.c_[rng.uniform(-0.5, 3.0, 6000), rng.uniform(-1.6, 1.6, 6000), np.zeros(6000)]
        table = np.c_[rng.uniform(1.0, 1.8, 1500), rng.uniform(-1.4, -0.6, 1500), np.full(1500, 0.75)]
        target = self.target + rng.uniform(-0.07, 0.07, (200, 3))
        self.points = np.concatenate([floor, table, target])

    def link(self, frame: str) -> np.ndarray:
        """map_tform_frame for the camera frames, through the URDF chain."""
        x, y, yaw = self.base
        m = T((x, y, 0), (0, 0, yaw)) @ STATIC[0][2] @ T((0.0771402, 0, 0.3938763 + self.torso)) @ STATIC[2][2]
        m = m @ T((0, 0, 0.05525), (PI, 0, 0)) @ Rz(self.pan) @ T((0, 0.026, -0.09075), (-PI / 2, PI / 2, 0))
        m = m @ Rz(self.tilt) @ STATIC[3][2] @ STATIC[4][2]
        if frame == "kinect2_ir_optical_frame":
            return m @ STATIC[5][2]
        return m @ STATIC[6][2] @ STATIC[7][2]

    def dynamic_tf(self) -> dict:
        s = stamp()
        x, y, yaw = self.base
        return {"transforms": [
            tf_msg("map", "odom", np.eye(4), s),
            tf_msg("odom", "base_link", T((x, y, 0), (0, 0, yaw)), s),
            tf_msg("linear_actuator_fixed_link", "linear_actuator_link", T((0.0771402, 0, 0.3938763 + self.torso)), s),
            tf_msg("pan_base_link", "pan_link", T((0, 0, 0.05525), (PI, 0, 0)) @ Rz(self.pan), s),
            tf_msg("pan_link", "tilt_link", T((0, 0.026, -0.09075), (-PI / 2, PI / 2, 0)) @ Rz(self.tilt), s),
        ]}

    @staticmethod
    def static_tf() -> dict:
        s = stamp()
        return {"transforms": [tf_msg(p, c, m, s) for p, c, m in STATIC]}

    @staticmethod
    def in_frustum(local: np.ndarray, near, far, hfov_deg=70.0, aspect=1.2) -> np.ndarray:
        th = math.tan(math.radians(hfov_deg) / 2)
        z = local[:, 2]
        return (z >= near) & (z <= far) & (np.abs(local[:, 0]) <= z * th) & (np.abs(local[:, 1]) <= z * th / aspect)

    def cloud(self) -> dict:
        m = np.linalg.inv(self.link("kinect2_ir_optical_frame"))
        local = self.points @ m[:3, :3].T + m[:3, 3]
        local = local[self.in_frustum(local, 0.5, 4.5)]
        n = len(local)
        buf = np.zeros(n + n // 10 + 1, dtype=np.dtype({"names": ["x", "y", "z", "rgb"], "formats": ["<f4"] * 4,
                                                         "offsets": [0, 4, 8, 16], "itemsize": 32}))
        buf["x"][:n], buf["y"][:n], buf["z"][:n] = local.T
        buf["x"][n:] = buf["y"][n:] = buf["z"][n:] = np.nan  # invalid depth pixels
        return {"header": {"seq": 0, "stamp": stamp(), "frame_id": "kinect2_ir_optical_frame"},
                "height": 1, "width": len(buf),
                "fields": [{"name": nm, "offset": off, "datatype": 7, "count": 1}
                           for nm, off in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))],
                "is_bigendian": False, "point_step": 32, "row_step": 32 * len(buf),
                "data": base64.b64encode(buf.tobytes()).decode("ascii"), "is_dense": False}

    def detections(self, ghost=False) -> dict:
        m = np.linalg.inv(self.link("kinect2_rgb_optical_frame"))
        local = m[:3, :3] @ self.target + m[:3, 3]
        dets = []
        if self.in_frustum(local[None], 0.5, 3.0)[0]:
            dets.append(_det("", local, self.target_size))
        if ghost:
            dets.append(_det("ghost_camera_optical_frame", (0.0, 0.0, 1.0), self.target_size))
        return {"header": {"seq": 0, "stamp": stamp(), "frame_id": "kinect2_rgb_optical_frame"}, "detections": dets}


def _det(frame, center, size) -> dict:
    pose = {"position": dict(zip("xyz", map(float, center))), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    return {"header": {"seq": 0, "stamp": stamp(), "frame_id": frame},
            "results": [{"id": TARGET_CLASS_ID, "score": 0.9, "pose": {"pose": pose, "covariance": [0.0] * 36}}],
            "bbox": {"center": pose, "size": dict(zip("xyz", map(float, size)))},
            "source_cloud": {"header": {"seq": 0, "stamp": stamp(), "frame_id": frame}, "height": 0, "width": 0,
                             "fields": [], "is_bigendian": False, "point_step": 0, "row_step": 0, "data": "",
                             "is_dense": True}}


class FakeRosbridge:
    """Serve a SimMovo on ws://127.0.0.1:<port>. Knobs: ``abort_base_goals`` (the next N move_base
    goals end ABORTED), ``drop_on_base_goal`` (close the websocket when the k-th base goal
    arrives, then keep serving reconnections), ``ghost`` (also report a detection in a frame TF
    does not know), ``hang_base_goals`` (base goals stay ACTIVE until cancelled). Also publishes
    the camera pose as geometry_msgs/PoseStamped in ``odom`` on ``/movo/camera_pose``. Records every goal, cancel, twist and spoken text."""

    def __init__(self, sim: SimMovo | None = None, actions=(MOVE_BASE, TORSO, HEAD)):
        self.sim = sim or SimMovo()
        self.actions = set(actions)
        self.abort_base_goals = 0
        self.drop_on_base_goal = None
        self.ghost = False
        self.hang_base_goals = False
        self.unpublished: set[str] = set()  # topics /rosapi/topics leaves out
        self.goals: dict[str, list[dict]] = {a: [] for a in (MOVE_BASE, TORSO, HEAD)}
        self.cancels: list[tuple[str, str]] = []
        self.twists: list[dict] = []
        self.speech: list[str] = []
        self.connections = 0
        self.closed_uncleanly = 0
        self.ops: list[tuple] = []  # (connection number, op, topic)
        self.errors: list[str] = []
        self._status: dict[str, dict[str, tuple[int, str]]] = {a: {} for a in actions}
        self._conn_objs: dict[int, dict] = {}
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="fake-rosbridge")
        self._thread.start()
        self._ready.wait(10)
        self.url = f"ws://127.0.0.1:{self.port}"

    # --- server plumbing ---------------------------------------------------------------------
    def _run(self):
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self._start())
        self._loop.run_forever()

    async def _start(self):
        self._server = await serve(self._handle, "127.0.0.1", 0, max_size=None, compression=None,
                                   close_timeout=1.0)
        self.port = self._server.sockets[0].getsockname()[1]
        self._tasks = [asyncio.ensure_future(self._periodic(0.1, self._pub_tf)),
                       asyncio.ensure_future(self._periodic(0.2, self._pub_status)),
                       asyncio.ensure_future(self._periodic(0.2, self._pub_detections)),
                       asyncio.ensure_future(self._periodic(0.25, self._pub_cloud)),
                       asyncio.ensure_future(self._periodic(0.1, self._pub_pose)),
                       asyncio.ensure_future(self._periodic(0.1, self._pub_joints)),
                       asyncio.ensure_future(self._periodic(0.25, self._pub_images))]
        self._ready.set()

    def close(self):
        async def stop():
            for t in self._tasks:
                t.cancel()
            self._server.close()
            try:
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
            except TimeoutError:
                pass
            rest = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in rest:
                t.cancel()
            await asyncio.gather(*rest, return_exceptions=True)
        asyncio.run_coroutine_threadsafe(stop(), self._loop).result(10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(10)

    async def _periodic(self, dt, fn):
        while True:
            await asyncio.sleep(dt)
            try:
                await fn()
            except Exception:  # noqa: BLE001 - keep the fake alive; the tests see the effect
                import traceback
                traceback.print_exc()

    async def _handle(self, ws):
        conn = {"ws": ws, "subs": {}, "last": {}, "out": asyncio.Queue()}
        self.connections += 1
        self._conn_objs[id(conn)] = conn
        writer = asyncio.ensure_future(self._writer(conn))
        try:
            async for raw in ws:
                try:
                    await self._on_message(conn, json.loads(raw))
                except Exception as e:  # noqa: BLE001 - recorded; the tests check there are none
                    self.errors.append(f"{type(e).__name__}: {e} in {raw[:200]}")
        except ConnectionClosed:  # a dropped client
            self.closed_uncleanly += 1
        finally:
            self._conn_objs.pop(id(conn), None)
            writer.cancel()

    @staticmethod
    async def _writer(conn):
        """Send this connection's outgoing frames in order; incoming ops never wait on the network."""
        while True:
            frame = await conn["out"].get()
            try:
                await conn["ws"].send(frame)
            except Exception:  # noqa: BLE001 - connection closing
                return

    async def _send(self, conn, topic, msg):
        rate = conn["subs"].get(topic)
        if rate is None:
            return
        now = time.monotonic()
        if rate and now - conn["last"].get(topic, 0.0) < rate / 1000.0:
            return
        if topic == "/kinect2/sd/points" and conn["out"].qsize() > 4:
            return  # a slow reader: drop clouds, as rosbridge's queue_length does
        conn["last"][topic] = now
        conn["out"].put_nowait(json.dumps({"op": "publish", "topic": topic, "msg": msg}))

    async def _broadcast(self, topic, msg_fn):
        conns = [c for c in list(self._conn_objs.values()) if topic in c["subs"]]
        if not conns:
            return
        msg = msg_fn()
        for c in conns:
            await self._send(c, topic, msg)

    # --- rosbridge ops -------------------------------------------------------------------------
    async def _on_message(self, conn, m):
        op = m.get("op")
        self.ops.append((self.connections, op, m.get("topic", "")))
        if op == "subscribe":
            conn["subs"][m["topic"]] = int(m.get("throttle_rate") or 0)
            if m["topic"] == "/tf_static":  # latched
                await self._send(conn, "/tf_static", self.sim.static_tf())
        elif op == "unsubscribe":
            conn["subs"].pop(m["topic"], None)
        elif op in ("advertise", "unadvertise"):
            pass
        elif op == "publish":
            await self._on_publish(conn, m["topic"], m["msg"])
        elif op == "call_service":
            if m["service"] == "/rosapi/topics":
                names = sorted(TOPIC_TYPES.keys() - self.unpublished)
                values, ok = {"topics": names, "types": [TOPIC_TYPES[t] for t in names]}, True
            else:
                values, ok = f"Service {m['service']} does not exist", False
            conn["out"].put_nowait(json.dumps({"op": "service_response", "service": m["service"], "id": m.get("id"),
                                              "values": values, "result": ok}))
        else:
            conn["out"].put_nowait(json.dumps({"op": "status", "level": "error", "id": m.get("id"),
                                              "msg": f"Unknown operation: {op}"}))

    async def _on_publish(self, conn, topic, msg):
        if topic == CMD_VEL:
            self.twists.append(msg)
        elif topic == VOICE:
            self.speech.append(msg["data"])
        elif topic.endswith("/cancel") and topic[: -len("/cancel")] in self.actions:
            action = topic[: -len("/cancel")]
            self.cancels.append((action, msg.get("id", "")))
            for gid, (st, _) in list(self._status[action].items()):
                if (not msg.get("id") or msg["id"] == gid) and st in (0, 1):
                    self._status[action][gid] = (2, "preempted by cancel")
                    res = {"header": {"seq": 0, "stamp": stamp(), "frame_id": ""},
                           "status": {"goal_id": {"stamp": {"secs": 0, "nsecs": 0}, "id": gid}, "status": 2,
                                      "text": "preempted by cancel"}, "result": {}}
                    await self._broadcast(action + "/result", lambda res=res: res)
        elif topic.endswith("/goal") and topic[: -len("/goal")] in self.actions:
            await self._on_goal(conn, topic[: -len("/goal")], msg)

    async def _on_goal(self, conn, action, msg):
        gid = msg["goal_id"]["id"]
        goal = msg["goal"]
        self.goals[action].append(goal)
        self._status[action][gid] = (1, "")
        if action == MOVE_BASE and self.drop_on_base_goal == len(self.goals[MOVE_BASE]):
            self.drop_on_base_goal = None
            conn["ws"].transport.abort()  # the network drops: no close handshake
            return
        if action == MOVE_BASE and self.hang_base_goals:
            return
        await asyncio.sleep(0.05)
        status, text, result = 3, "", {}
        if action == MOVE_BASE:
            tp = goal["target_pose"]
            if tp["header"]["frame_id"].lstrip("/") != "map":
                status, text = 4, f"unknown goal frame {tp['header']['frame_id']}"
            elif self.abort_base_goals > 0:
                self.abort_base_goals -= 1
                status, text = 4, "Failed to find a valid plan. Even after executing recovery behaviors."
            else:
                p, q = tp["pose"]["position"], tp["pose"]["orientation"]
                yaw = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_euler("xyz")[2]
                self.sim.base = [p["x"], p["y"], yaw]
        else:
            names = goal["trajectory"]["joint_names"]
            want = ["linear_joint"] if action == TORSO else ["pan_joint", "tilt_joint"]
            if names != want:
                status, text, result = 5, f"joints {names} != {want}", {"error_code": -2, "error_string": "INVALID_JOINTS"}
            else:
                pos = goal["trajectory"]["points"][-1]["positions"]
                if action == TORSO:
                    self.sim.torso = float(np.clip(pos[0], 0.0, 0.472))
                else:
                    self.sim.pan, self.sim.tilt = (float(np.clip(v, -math.pi / 2, math.pi / 2)) for v in pos)
                result = {"error_code": 0, "error_string": ""}
        if self._status[action].get(gid, (1,))[0] != 1:  # cancelled meanwhile
            return
        self._status[action][gid] = (status, text)
        res = {"header": {"seq": 0, "stamp": stamp(), "frame_id": ""},
               "status": {"goal_id": msg["goal_id"], "status": status, "text": text}, "result": result}
        await self._broadcast(action + "/result", lambda: res)
        await self._pub_status()

    # --- periodic publishers ----------------------------------------------------------------------
    async def _pub_tf(self):
        await self._broadcast("/tf", self.sim.dynamic_tf)

    async def _pub_status(self):
        for action in self.actions:
            def msg(action=action):
                return {"header": {"seq": 0, "stamp": stamp(), "frame_id": ""},
                        "status_list": [{"goal_id": {"stamp": {"secs": 0, "nsecs": 0}, "id": gid}, "status": st,
                                         "text": tx} for gid, (st, tx) in self._status[action].items()]}
            await self._broadcast(action + "/status", msg)

    async def _pub_detections(self):
        await self._broadcast("/genmos/detections", lambda: self.sim.detections(self.ghost))

    async def _pub_pose(self):
        def msg():
            m = self.sim.link("kinect2_rgb_optical_frame")  # map == odom here
            q = Rotation.from_matrix(m[:3, :3]).as_quat()
            return {"header": {"seq": 0, "stamp": stamp(), "frame_id": "odom"},
                    "pose": {"position": dict(zip("xyz", map(float, m[:3, 3]))),
                             "orientation": dict(zip("xyzw", map(float, q)))}}
        await self._broadcast("/movo/camera_pose", msg)

    async def _pub_joints(self):
        await self._broadcast("/joint_states", lambda: {
            "header": {"seq": 0, "stamp": stamp(), "frame_id": ""},
            "name": ["linear_joint", "pan_joint", "tilt_joint", "right_shoulder_pan_joint"],
            "position": [self.sim.torso, self.sim.pan, self.sim.tilt, 0.0], "velocity": [], "effort": []})

    async def _pub_images(self):
        def color():  # bgr8 with 4 bytes of row padding
            h, w = IMAGE_RGB.shape[:2]
            rows = np.concatenate([IMAGE_RGB[:, :, ::-1].reshape(h, 3 * w), np.zeros((h, 4), np.uint8)], axis=1)
            return {"header": {"seq": 0, "stamp": stamp(), "frame_id": "kinect2_rgb_optical_frame"}, "height": h,
                    "width": w, "encoding": "bgr8", "is_bigendian": 0, "step": 3 * w + 4,
                    "data": base64.b64encode(rows.tobytes()).decode("ascii")}

        def depth():  # 16UC1 millimetres
            h, w = IMAGE_DEPTH_MM.shape
            return {"header": {"seq": 0, "stamp": stamp(), "frame_id": "kinect2_rgb_optical_frame"}, "height": h,
                    "width": w, "encoding": "16UC1", "is_bigendian": 0, "step": 2 * w,
                    "data": base64.b64encode(IMAGE_DEPTH_MM.astype("<u2").tobytes()).decode("ascii")}
        await self._broadcast("/kinect2/qhd/image_color_rect", color)
        await self._broadcast("/kinect2/qhd/image_depth_rect", depth)

    async def _pub_cloud(self):
        await self._broadcast("/kinect2/sd/points", self.sim.cloud)
