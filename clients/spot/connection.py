"""Connecting to Spot with bosdyn-client: authenticate, time-sync, lease, power.

Credentials come from the environment variables the SDK itself reads
(``BOSDYN_CLIENT_USERNAME`` / ``BOSDYN_CLIENT_PASSWORD``, as
``bosdyn.client.util.authenticate`` does), never from the command line.
:func:`connect` is a context manager: on exit it shuts the lease keep-alive
down and returns the lease, optionally powers the robot off safely, and stops
the SDK's time-sync and token threads.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass

import bosdyn.client
from bosdyn.client.auth import InvalidLoginError
from bosdyn.client.exceptions import Error as BosdynError
from bosdyn.client.exceptions import RpcError
from bosdyn.client.image import ImageClient
from bosdyn.client.lease import LeaseClient, LeaseKeepAlive
from bosdyn.client.network_compute_bridge_client import NetworkComputeBridgeClient
from bosdyn.client.robot_command import RobotCommandBuilder, RobotCommandClient, blocking_stand
from bosdyn.client.robot_state import RobotStateClient

from .settings import SpotSettings

log = logging.getLogger("genmos_clients.spot.connection")

USERNAME_ENV = "BOSDYN_CLIENT_USERNAME"
PASSWORD_ENV = "BOSDYN_CLIENT_PASSWORD"


class SpotConnectError(RuntimeError):
    """Connecting, logging in, time-syncing, taking the lease or powering on failed."""


@dataclass
class SpotConnection:
    """The connected robot and the service clients the GenMOS client uses."""

    robot: object
    command: RobotCommandClient
    state: RobotStateClient
    image: ImageClient
    lease: LeaseClient
    ncb: NetworkComputeBridgeClient | None
    keepalive: LeaseKeepAlive


def credentials_from_env(env=os.environ) -> tuple[str, str]:
    user, password = env.get(USERNAME_ENV), env.get(PASSWORD_ENV)
    if not user or not password:
        raise SpotConnectError(f"set {USERNAME_ENV} and {PASSWORD_ENV} in the environment to the robot's "
                               "user name and password (never pass them on the command line)")
    return user, password


@contextlib.contextmanager
def connect(host: str, s: SpotSettings, need_ncb: bool):
    """Yield a SpotConnection to the robot at ``host``; raise SpotConnectError with the reason."""
    user, password = credentials_from_env()
    try:
        sdk = bosdyn.client.create_standard_sdk(s.client_name, cert_resource_glob=s.ca_cert)
    except OSError as e:
        raise SpotConnectError(f"cannot load the robot CA certificate {s.ca_cert!r}: {e}") from None
    robot = sdk.create_robot(host)
    robot.update_secure_channel_port(s.port)
    with contextlib.ExitStack() as stack:
        stack.enter_context(robot)  # on exit: stops the SDK's time-sync and token refresh threads
        try:
            robot.authenticate(user, password, timeout=s.rpc_timeout_s)
        except InvalidLoginError:
            raise SpotConnectError(f"Spot at {host} refused the login of user {user!r}: check "
                                   f"{USERNAME_ENV} / {PASSWORD_ENV}") from None
        except RpcError as e:
            raise SpotConnectError(f"cannot reach Spot at {host}:{s.port} ({type(e).__name__}): is the robot on "
                                   "and reachable, and are spot.port and spot.ca_cert (TLS) right?") from None
        try:
            robot.time_sync.wait_for_sync(timeout_sec=s.time_sync_timeout_s)
        except BosdynError as e:
            raise SpotConnectError(f"time sync with Spot failed: {type(e).__name__}: {e}") from None
        try:
            lease_client = robot.ensure_client(LeaseClient.default_service_name)
            lease_client.take(timeout=s.rpc_timeout_s)
        except BosdynError as e:
            raise SpotConnectError(f"cannot take the body lease: {type(e).__name__}: {e}") from None
        keepalive = LeaseKeepAlive(lease_client, must_acquire=True, return_at_exit=True,
                                   on_failure_callback=_lease_lost)
        stack.callback(keepalive.shutdown)
        conn = SpotConnection(
            robot=robot,
            command=robot.ensure_client(RobotCommandClient.default_service_name),
            state=robot.ensure_client(RobotStateClient.default_service_name),
            image=robot.ensure_client(ImageClient.default_service_name),
            lease=lease_client,
            ncb=robot.ensure_client(NetworkComputeBridgeClient.default_service_name) if need_ncb else None,
            keepalive=keepalive,
        )
        if s.power_off_at_exit:
            stack.callback(_safe_power_off, robot)
        if s.power_on:
            try:
                robot.power_on(timeout_sec=20, update_frequency=5.0)
                blocking_stand(conn.command, timeout_sec=10, update_frequency=5.0)
            except BosdynError as e:
                raise SpotConnectError(f"cannot power on and stand (is an E-Stop endpoint registered, "
                                       f"e.g. from the tablet?): {type(e).__name__}: {e}") from None
        log.info("connected to Spot at %s:%d (lease taken%s)", host, s.port, ", powered on" if s.power_on else "")
        yield conn


def send_stop(command_client, timeout: float) -> None:
    """One stop command (``RobotCommandBuilder.stop_command()``); raises the SDK's error on failure."""
    command_client.robot_command(RobotCommandBuilder.stop_command(), timeout=timeout)


def _safe_power_off(robot) -> None:
    try:
        robot.power_off(cut_immediately=False, timeout_sec=20)
        log.info("Spot sat down and powered off")
    except BosdynError as e:
        log.warning("safe power off failed: %s: %s", type(e).__name__, e)


def _lease_lost(err) -> None:
    log.warning("could not retain the lease (connection to Spot lost?): %s: %s", type(err).__name__, err)
