"""GenMOS gRPC server: servicer, agent registry and lifecycle, wire <-> numpy conversion.

``create_server(settings) -> (server, port)`` and ``serve(settings)`` live in
:mod:`genmos.server.app` (imported lazily here so ``import genmos.server`` is cheap).
"""


def __getattr__(name):
    if name in ("create_server", "serve", "ServerSettings"):
        from genmos.server import app

        return getattr(app, name)
    raise AttributeError(name)
