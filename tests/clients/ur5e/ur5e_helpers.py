"""Helpers of the UR5e tests: the fake Viam machine's process handle, its geometry, ``ur5e:`` sections.

The fake (the SDK's own server, ``ur5e_fake.py``) runs in its own process because
``viam.rpc.server`` (grpclib's reflection protos) and ``genmos.server`` (grpcio's
``grpc_reflection``) register the same ``grpc.reflection.v1alpha`` protos, and one
process's descriptor pool refuses the second.
The Viam *client* side coexists with the GenMOS server.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
# where the fake's camera sits on the flange: optical frame (z out of the lens) in the ee frame
MOUNT_POS = (0.0, -0.06, 0.04)
MOUNT_QUAT = (0.0, 0.0, 0.0, 1.0)
START_CAM = (0.3, 0.0, 0.55)            # camera start position (base frame), looking away from the cup
START_LOOK = (0.3, -0.7, 0.0)
API_KEY, API_KEY_ID = "fake-secret-key", "3fa85f64-5717-4562-b3fc-2c963f66afa6"


def optical_matrix(position, target) -> np.ndarray:
    """4x4 optical frame at ``position`` looking at ``target`` (x right, y down, z forward)."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    m[:3, 3] = position
    return m


def mount_matrix() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(MOUNT_QUAT).as_matrix()
    m[:3, 3] = MOUNT_POS
    return m


def section(**over) -> dict:
    """A ``ur5e:`` section for the plain-text fake (no key) with overrides merged one level deep."""
    s = {
        "connection": {"credentials": "none", "insecure": True, "disable_webrtc": True,
                       "initial_connection_attempts": 1, "call_timeout_s": 10.0, "move_timeout_s": 10.0,
                       "dial_timeout_s": 5.0},
        "frames": {"camera_in_ee": {"position": list(MOUNT_POS), "orientation": list(MOUNT_QUAT)}},
        "detector": {"labels": {"cup": "cup"}, "min_confidence": 0.5},
    }
    for k, v in over.items():
        s[k] = {**s[k], **v} if isinstance(v, dict) and isinstance(s.get(k), dict) else v
    return s


class FakeViam:
    """Handle on a running fake machine process: ``address``, ``log()``, ``count(cmd)``, ``close()``."""

    def __init__(self, tmp: Path, *, secure=False, **world):
        self.log_path = tmp / f"fake-viam-{id(self)}.jsonl"
        mount = mount_matrix()
        spec = {"mount": mount.tolist(),
                "start_ee": (optical_matrix(START_CAM, START_LOOK) @ np.linalg.inv(mount)).tolist(), **world}
        env = dict(os.environ)
        argv = [sys.executable, str(HERE / "ur5e_fake.py"), "--log", str(self.log_path), "--world", json.dumps(spec)]
        if secure:
            env.update(FAKE_VIAM_API_KEY=API_KEY, FAKE_VIAM_API_KEY_ID=API_KEY_ID)
            argv += ["--tls-dir", str(tmp)]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline()
        if not line.startswith("LISTENING "):
            self.proc.kill()
            raise RuntimeError(f"fake Viam machine did not start: {line!r} {self.proc.stderr.read()}")
        self.address = line.split()[1]

    def log(self) -> list[dict]:
        if not self.log_path.exists():
            return []
        return [json.loads(line) for line in self.log_path.read_text().splitlines() if line.strip()]

    def count(self, cmd: str) -> int:
        return sum(1 for e in self.log() if e["cmd"] == cmd)

    def details(self, cmd: str) -> list:
        return [e["detail"] for e in self.log() if e["cmd"] == cmd]

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self.proc.stderr.close()


