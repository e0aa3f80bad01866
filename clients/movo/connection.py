"""The rosbridge connection (roslibpy ``Ros``): connect, subscribe, notice a drop, close.

roslibpy's transport is chosen per connection (``settings.transport``; ``asyncio`` by
default: an event loop on a background thread that is torn down at ``close()``; Twisted's
reactor cannot be restarted in one process, and txaio allows one framework per process).
Callbacks run on that thread; they only store messages (:class:`Latest`), the Robot
methods decode them on the caller's thread.
"""

from __future__ import annotations

import logging
import threading
import time

import roslibpy
from roslibpy.core import RosTimeoutError
from roslibpy.ros1.actionlib import ActionClient

log = logging.getLogger("genmos_clients.movo")


class RosbridgeUnreachable(ConnectionError):
    """No websocket connection to rosbridge could be made."""


class RosbridgeConnectionLost(ConnectionError):
    """The rosbridge connection dropped (or was closed) during the search."""


class Latest:
    """The latest message of a topic, with a counter to wait for a newer one."""

    def __init__(self):
        self._cond = threading.Condition()
        self.msg = None
        self.count = 0

    def put(self, msg) -> None:
        with self._cond:
            self.msg, self.count = msg, self.count + 1
            self._cond.notify_all()

    def wait_newer(self, count: int, timeout: float, alive=lambda: True):
        """The first message after ``count`` arrived, or None after ``timeout`` s (or once not ``alive()``)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count <= count:
                left = deadline - time.monotonic()
                if left <= 0 or not alive():
                    return None
                self._cond.wait(min(left, 0.1))
            return self.msg


class Connection:
    """One websocket to rosbridge at ``url`` (``ws://HOST:9090``)."""

    def __init__(self, url: str, transport: str = "asyncio"):
        self.url = url
        self.transport = transport
        self.ros: roslibpy.Ros | None = None
        self.topics: list[roslibpy.Topic] = []
        self.actions: list[ActionClient] = []
        self._lost = threading.Event()
        self._closing = False

    def connect(self, timeout: float) -> None:
        """Open the websocket; raises RosbridgeUnreachable after ``timeout`` s."""
        self.ros = roslibpy.Ros(self.url, transport=self.transport)
        try:
            self.ros.run(timeout=timeout)
        except RosTimeoutError:
            self.ros.terminate()
            raise RosbridgeUnreachable(
                f"cannot reach rosbridge at {self.url} within {timeout:g} s: is rosbridge_server running "
                "there (roslaunch rosbridge_server rosbridge_websocket.launch) and the port open?") from None
        self.ros.on("close", self._on_close)
        log.info("connected to rosbridge at %s", self.url)

    def _on_close(self, *_):
        if not self._closing and not self._lost.is_set():
            log.error("rosbridge connection to %s lost", self.url)
            self._lost.set()

    @property
    def connected(self) -> bool:
        return self.ros is not None and self.ros.is_connected

    def alive(self) -> bool:
        """False once the connection dropped or ``close()`` began."""
        return not self._lost.is_set() and not self._closing

    def check(self, what: str) -> None:
        """Raise RosbridgeConnectionLost if the connection is gone (``what``: the caller's task)."""
        if self._closing:
            raise RosbridgeConnectionLost(f"the rosbridge connection to {self.url} was closed ({what})")
        if self._lost.is_set():
            raise RosbridgeConnectionLost(f"rosbridge connection to {self.url} lost ({what})")

    def wait_reconnected(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for roslibpy's automatic reconnection; True when connected."""
        deadline = time.monotonic() + timeout
        while not self.connected and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.connected

    # --- topics and actions -----------------------------------------------------------------
    def subscribe(self, name: str, msg_type: str, callback, **kw) -> None:
        t = roslibpy.Topic(self.ros, name, msg_type, **kw)
        t.subscribe(callback)
        self.topics.append(t)

    def publisher(self, name: str, msg_type: str) -> roslibpy.Topic:
        t = roslibpy.Topic(self.ros, name, msg_type)
        t.advertise()
        return t

    def action_client(self, name: str, action_type: str) -> ActionClient:
        """A ROS 1 actionlib client; raises ConnectionError when the server sends no status."""
        try:
            client = ActionClient(self.ros, name, action_type)
        except RosTimeoutError:
            raise ConnectionError(
                f"action server {name} ({action_type}) sent no status within 3 s: is it running? "
                "(set its name in the config's movo: section)") from None
        self.actions.append(client)
        return client

    def warn_missing_topics(self, ignore=()) -> None:
        """Warn about subscribed topics nobody publishes (asks rosapi, which rosbridge's launch file starts)."""
        try:
            known = set(self.ros.get_topics())
        except Exception as e:  # noqa: BLE001 - rosapi is optional; the subscriptions still work
            log.debug("rosapi topic list unavailable: %s", e)
            return
        for t in self.topics:
            if t.name not in known and t.name not in ignore:
                log.warning("topic %s (%s) is not published on the robot (rosapi/topics): check the "
                            "movo: section of the config", t.name, t.message_type)

    def close(self) -> None:
        """Unsubscribe, withdraw the action clients, close the websocket and stop roslibpy's loop."""
        if self.ros is None:
            return
        self._closing = True
        try:
            if self.ros.is_connected:
                for t in self.topics:
                    t.unsubscribe()
                for c in self.actions:
                    c.dispose()
                closed = threading.Event()
                self.ros.on("close", lambda *_: closed.set())
                self.ros.close()
                closed.wait(2.0)  # let the close handshake finish before the event loop stops
        except Exception as e:  # noqa: BLE001 - closing is best effort
            log.warning("closing the rosbridge connection: %s", e)
        self.ros.terminate()  # stops roslibpy's event loop: no reconnect attempts after this
