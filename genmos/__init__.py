"""GenMOS: generalized 3D multi-object search as a robot-independent gRPC service."""

__version__ = "0.1.0"
