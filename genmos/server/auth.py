"""Who may call what: bearer tokens (``--auth-tokens FILE``), TLS credentials and the exposure rule.

Token file (YAML)::

    tokens:
      - name: spot-1                 # shown in logs instead of the token
        sha256: 9f86d0...            # hex SHA-256 of the token (or `token: <plain text>`)
        robots: [spot-1]             # robot ids this token may act for
      - name: ops
        token_file: ops.token        # the token is this file's text (stripped); relative to this file
        robots: []
        see_all: true                # may read every agent (GetObjectBeliefs, GetRobotBelief, ListenServer)
        reset: true                  # may call Reset

A client sends ``authorization: Bearer <token>`` metadata. With a token table,
a GenMOS call without a known token is UNAUTHENTICATED; a token acting for a
robot id it does not name is PERMISSION_DENIED (reads are allowed with
``see_all``; Reset needs ``reset``). Health is never authenticated.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
from dataclasses import dataclass
from pathlib import Path

import grpc
import yaml

from genmos.errors import InvalidInputError
from genmos.ids import check_id, one_line, shown
from genmos.server.errors import PermissionDeniedError, UnauthenticatedError

READ_METHODS = frozenset({"GetObjectBeliefs", "GetRobotBelief", "ListenServer"})
MIN_TOKEN_CHARS = 16


@dataclass(frozen=True)
class Principal:
    """What one token may do."""

    name: str
    robots: frozenset[str]
    see_all: bool = False
    reset: bool = False

    def authorize(self, method: str, robot_id: str | None) -> None:
        """Raise PermissionDeniedError unless this principal may call ``method`` on ``robot_id``."""
        if method == "Reset":
            if not self.reset:
                raise PermissionDeniedError(f"token {self.name!r} may not call Reset")
            return
        if robot_id in self.robots or (self.see_all and method in READ_METHODS):
            return
        raise PermissionDeniedError(f"token {self.name!r} may not act for robot {shown(robot_id)}")


def _digest(token: str) -> bytes:
    return hashlib.sha256(token.encode("utf-8")).digest()


class TokenTable:
    """Tokens by SHA-256 digest (only digests are kept in memory)."""

    def __init__(self, principals: dict[bytes, Principal]):
        if not principals:
            raise InvalidInputError("the token file names no token")
        self._by_digest = dict(principals)

    @classmethod
    def load(cls, path: str | Path) -> TokenTable:
        """Parse a token file (format in the module doc); InvalidInputError naming the bad entry."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as e:
            raise InvalidInputError(f"cannot read token file {path}: {one_line(str(e), 300)}") from None
        if not isinstance(data, dict) or not isinstance(data.get("tokens"), list) or set(data) != {"tokens"}:
            raise InvalidInputError(f"token file {path} must be a mapping with one key, tokens: a list")
        out: dict[bytes, Principal] = {}
        names = set()
        for i, e in enumerate(data["tokens"]):
            where = f"token file {path}: tokens[{i}]"
            if not isinstance(e, dict):
                raise InvalidInputError(f"{where} must be a mapping")
            unknown = set(e) - {"name", "token", "sha256", "token_file", "robots", "see_all", "reset"}
            if unknown:
                raise InvalidInputError(f"{where} has unknown keys {sorted(map(str, unknown))}")
            name = e.get("name")
            if not isinstance(name, str) or not name or name in names:
                raise InvalidInputError(f"{where}.name must be a unique non-empty string")
            names.add(name)
            secrets = [k for k in ("token", "sha256", "token_file") if k in e]
            if len(secrets) != 1:
                raise InvalidInputError(f"{where} needs exactly one of token, sha256, token_file")
            if "sha256" in e:
                try:
                    digest = bytes.fromhex(str(e["sha256"]))
                except ValueError:
                    digest = b""
                if len(digest) != 32:
                    raise InvalidInputError(f"{where}.sha256 must be 64 hex digits")
            else:
                if "token_file" in e:
                    try:
                        tf = Path(e["token_file"])
                        token = (tf if tf.is_absolute() else path.parent / tf).read_text().strip()
                    except (OSError, TypeError) as err:
                        raise InvalidInputError(f"{where}.token_file: {err}") from None
                else:
                    token = e["token"]
                if not isinstance(token, str) or len(token) < MIN_TOKEN_CHARS:
                    raise InvalidInputError(f"{where}: a token must be a string of >= {MIN_TOKEN_CHARS} chars")
                digest = _digest(token)
            robots = e.get("robots", [])
            if not isinstance(robots, list):
                raise InvalidInputError(f"{where}.robots must be a list of robot ids")
            robots = frozenset(check_id(r, f"{where}.robots entry") for r in robots)
            flags = {k: e.get(k, False) for k in ("see_all", "reset")}
            for k, v in flags.items():
                if not isinstance(v, bool):
                    raise InvalidInputError(f"{where}.{k} must be true or false")
            if digest in out:
                raise InvalidInputError(f"{where}: the same token is listed twice")
            out[digest] = Principal(name=name, robots=robots, **flags)
        return cls(out)

    def principal(self, metadata) -> Principal:
        """The principal of a call's ``authorization: Bearer <token>`` metadata, else UnauthenticatedError."""
        header = None
        for key, value in metadata or ():
            if key == "authorization":
                header = value if isinstance(value, str) else value.decode("latin-1")
                break
        if header is None:
            raise UnauthenticatedError("no token: send 'authorization: Bearer <token>' metadata")
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise UnauthenticatedError("the authorization metadata must read 'Bearer <token>'")
        digest = _digest(token.strip())
        for known, principal in self._by_digest.items():  # constant time per entry
            if hmac.compare_digest(known, digest):
                return principal
        raise UnauthenticatedError("unknown token")


# --- transport ------------------------------------------------------------------------------
def is_loopback(host: str) -> bool:
    """True for localhost and loopback addresses (127.0.0.0/8, ::1)."""
    h = host.strip("[]")
    if h == "localhost":
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def server_credentials(cert: str | Path, key: str | Path, client_ca: str | Path | None = None):
    """TLS server credentials from PEM files; with ``client_ca`` clients must present a certificate it signed."""
    try:
        pair = (Path(key).read_bytes(), Path(cert).read_bytes())
        ca = Path(client_ca).read_bytes() if client_ca is not None else None
    except OSError as e:
        raise InvalidInputError(f"cannot read TLS file: {e}") from None
    return grpc.ssl_server_credentials([pair], root_certificates=ca, require_client_auth=ca is not None)


def exposure_problem(host: str, tls: bool, tokens: bool, insecure: bool) -> str | None:
    """Why binding ``host`` this way is refused (None when allowed)."""
    if insecure or is_loopback(host) or (tls and tokens):
        return None
    missing = " and ".join(m for m, ok in (("TLS (--tls-cert/--tls-key)", tls), ("tokens (--auth-tokens)", tokens)) if not ok)
    return (
        f"refusing to serve {host} without {missing}: any host on the network could read and "
        "control every agent. Give them, bind 127.0.0.1, or pass --insecure on a trusted network"
    )


class AuthInterceptor(grpc.ServerInterceptor):
    """Checks every GenMOS call against a :class:`TokenTable` (health and reflection pass)."""

    def __init__(self, tokens: TokenTable):
        self.tokens = tokens

    def intercept_service(self, continuation, handler_call_details):
        from genmos.server.interceptors import method_name, robot_id_of, wrap_handler

        method = method_name(handler_call_details)
        handler = continuation(handler_call_details)
        if method is None:
            return handler

        def check(request, context) -> None:
            self.tokens.principal(context.invocation_metadata()).authorize(method, robot_id_of(request))

        def unary(behavior):
            def wrapped(request, context):
                check(request, context)
                return behavior(request, context)

            return wrapped

        def stream(behavior):
            def wrapped(request, context):
                check(request, context)
                yield from behavior(request, context)

            return wrapped

        return wrap_handler(handler, unary=unary, stream=stream)
