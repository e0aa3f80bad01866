"""The Viam SDK (asyncio, grpclib) behind a synchronous facade: one event loop in a background thread.

:class:`SdkLoop` runs coroutines on its loop with ``asyncio.run_coroutine_threadsafe`` and
waits with a timeout; :func:`connect` dials the machine with
``RobotClient.at_address`` (API key from the environment) and closes the client and the
loop on exit. Errors a person must act on are :class:`ViamConnectionError`; calls that
lost the machine raise :class:`MachineUnreachable`.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import logging
import os
import threading
import uuid
from collections.abc import Coroutine, Iterator, Mapping
from typing import Any

from genmos_clients.ur5e.config import ConnectionConfig
from grpclib import GRPCError, Status
from grpclib.exceptions import StreamTerminatedError
from viam.robot.client import RobotClient
from viam.rpc.dial import DialOptions

log = logging.getLogger("genmos_clients.ur5e")

# statuses that mean "the machine or the network is gone", not "the machine refused"
LOST_STATUSES = (Status.UNAVAILABLE, Status.DEADLINE_EXCEEDED, Status.CANCELLED, Status.UNAUTHENTICATED)


class ViamConnectionError(RuntimeError):
    """Connecting to the Viam machine failed (credentials, address, TLS); the message says what to fix."""


class MachineUnreachable(RuntimeError):
    """An SDK call lost the machine (connection dropped, no answer within the timeout)."""


def is_lost(e: BaseException) -> bool:
    """True if ``e`` means the connection is gone rather than the machine refusing the request."""
    if isinstance(e, GRPCError):
        return e.status in LOST_STATUSES
    return isinstance(e, (StreamTerminatedError, ConnectionError, OSError, TimeoutError,
                          asyncio.TimeoutError, MachineUnreachable))


class SdkLoop:
    """An asyncio event loop in a daemon thread; ``run(coro, timeout)`` is the synchronous bridge."""

    def __init__(self, name: str = "viam-sdk"):
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._main, name=name, daemon=True)
        self._thread.start()

    def _main(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.run_forever()

    def run(self, coro: Coroutine, timeout: float, what: str = "Viam call") -> Any:
        """Run ``coro`` on the loop; its result, or its exception; MachineUnreachable after ``timeout`` s."""
        if self.loop.is_closed():
            coro.close()
            raise MachineUnreachable(f"{what}: the SDK event loop is closed")
        fut = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return fut.result(timeout)
        except concurrent.futures.TimeoutError:
            fut.cancel()
            raise MachineUnreachable(f"{what}: no answer from the machine within {timeout:g} s") from None
        except BaseException:  # Ctrl-C / SIGTERM while waiting: cancel the call (the RPC) too
            fut.cancel()
            raise

    def close(self, timeout: float = 5.0) -> None:
        """Cancel the loop's remaining tasks, stop it, join the thread and close the loop."""
        if self.loop.is_closed():
            return

        async def _cancel_rest():
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(_cancel_rest(), self.loop).result(timeout)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout)
        if not self._thread.is_alive():
            self.loop.close()


def read_credentials(cfg: ConnectionConfig, environ: Mapping[str, str] | None = None) -> tuple[str, str] | None:
    """(api_key, api_key_id) from the environment, or None when ``credentials: none``.

    Raises ViamConnectionError naming the missing variable or a key id that is not a UUID.
    """
    if cfg.credentials == "none":
        return None
    env = os.environ if environ is None else environ
    key, key_id = env.get(cfg.api_key_env, ""), env.get(cfg.api_key_id_env, "")
    missing = [n for n, v in ((cfg.api_key_env, key), (cfg.api_key_id_env, key_id)) if not v]
    if missing:
        raise ViamConnectionError(
            f"set the environment variable{'s' if len(missing) > 1 else ''} {' and '.join(missing)} "
            "(the machine's API key and API key id, from the Viam app's CONNECT tab); credentials are "
            "never taken from the command line (or set ur5e.connection.credentials: none for a machine "
            "without authentication)")
    try:
        uuid.UUID(key_id)
    except ValueError:
        raise ViamConnectionError(f"{cfg.api_key_id_env} must be the API key id, a UUID; got {key_id!r}") from None
    return key, key_id


def robot_options(cfg: ConnectionConfig, creds: tuple[str, str] | None) -> RobotClient.Options:
    """RobotClient.Options for ``cfg``: the API key (if any) plus the configured DialOptions."""
    if creds is not None:
        opts = RobotClient.Options.with_api_key(api_key=creds[0], api_key_id=creds[1])
        dial = opts.dial_options
    else:
        dial = DialOptions()
        opts = RobotClient.Options(dial_options=dial)
    dial.insecure = cfg.insecure
    dial.disable_webrtc = cfg.disable_webrtc
    dial.timeout = cfg.dial_timeout_s
    dial.initial_connection_attempt_timeout = cfg.dial_timeout_s
    dial.initial_connection_attempts = cfg.initial_connection_attempts
    return opts


@contextlib.contextmanager
def connect(address: str, cfg: ConnectionConfig,
            environ: Mapping[str, str] | None = None) -> Iterator[tuple[SdkLoop, RobotClient]]:
    """Dial the machine at ``address``; yields (loop, RobotClient); closes both on exit."""
    creds = read_credentials(cfg, environ)
    sdk = SdkLoop()
    try:
        try:
            machine = sdk.run(RobotClient.at_address(address, robot_options(cfg, creds)),
                              cfg.dial_timeout_s * max(1, cfg.initial_connection_attempts) + 5.0,
                              f"connecting to {address}")
        except GRPCError as e:
            if e.status in (Status.UNAUTHENTICATED, Status.PERMISSION_DENIED):
                raise ViamConnectionError(
                    f"the Viam machine at {address} refused the API key ({e.status.name}: {e.message}); "
                    f"check {cfg.api_key_env} and {cfg.api_key_id_env}") from None
            raise ViamConnectionError(f"could not connect to the Viam machine at {address}: "
                                      f"{e.status.name}: {e.message}") from None
        except (MachineUnreachable, ConnectionError, OSError) as e:
            raise ViamConnectionError(
                f"could not connect to the Viam machine at {address}: {e} (is the address right, the "
                "machine online, ur5e.connection.insecure / disable_webrtc set for it, and an API key "
                "given if it needs one?)") from None
        except Exception as e:  # noqa: BLE001 - the SDK raises plain errors (ValueError, ViamError)
            raise ViamConnectionError(f"could not connect to the Viam machine at {address}: "
                                      f"{type(e).__name__}: {e}") from None
        try:
            yield sdk, machine
        finally:
            try:
                sdk.run(machine.close(), cfg.call_timeout_s, "closing the machine connection")
            except Exception as e:  # noqa: BLE001 - closing a lost connection may fail
                log.debug("closing the Viam connection: %s", e)
    finally:
        sdk.close()
