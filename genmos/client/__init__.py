"""GenMOS Python client SDK: ``GenMOSClient``, ``SearchLoop`` and plain result types.

Depends only on grpc, numpy and ``genmos.proto`` (a robot adapter installs
without the server's dependencies). Names are imported lazily.
"""

_EXPORTS = {
    "GenMOSClient": "genmos.client.client",
    "SearchLoop": "genmos.client.loop",
    "SearchResult": "genmos.client.loop",
    "StepRecord": "genmos.client.loop",
    "Robot": "genmos.client.robot",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(name)
    import importlib

    return getattr(importlib.import_module(module), name)
