"""Rerun recordings of searches: the server's per-agent recorder, the simulator's ground truth,
``genmos view``. Everything here imports ``rerun`` only when recording is switched on.

``genmos.record.recorder``  :class:`Recorder` (the servicer's hooks, a writer thread) and the
                            no-op :data:`NULL_RECORDER`
``genmos.record.agent_log`` what one agent's recording holds (entity paths, archetypes)
``genmos.record.sim``       an in-process server that records, plus the simulator's ground truth
``genmos.record.read``      read a ``.rrd`` back with Rerun's own chunk reader
``genmos.record.view``      ``genmos view FILE.rrd``
"""

from genmos.record.recorder import NULL_RECORDER, NullRecorder, Recorder

__all__ = ["NULL_RECORDER", "NullRecorder", "Recorder"]
