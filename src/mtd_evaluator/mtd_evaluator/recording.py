"""One run, one MCAP bag: every topic of the graph, sim-time stamps, bounded loss.

Used by the evaluator node (raw CDR straight off the subscriptions) and by
`mtd sim --bag` (messages built by the same converters), so both write the
same file. Chunks are closed every `flush_steps` steps, so a recorder
killed with SIGKILL loses at most that much sim time (1 s by default).
"""

import struct

from rclpy.serialization import serialize_message

from mtd_interfaces import topics

from .bag import BagWriter

_STAMP = struct.Struct('<iI')


def stamp_ns(topic, data):
    """Sim time (ns) a serialized message belongs to, read from its CDR header, or None."""
    try:
        if topic == topics.MARKERS:
            sec, nsec = _STAMP.unpack_from(data, 8)       # first marker's header, after the sequence length
        elif topic in (topics.HISTOGRAM, topics.EVENTS):
            return None
        else:
            sec, nsec = _STAMP.unpack_from(data, 4)       # header.stamp (or Clock.clock) after encapsulation
    except struct.error:
        return None
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


class RunRecorder:
    def __init__(self, path, scenario, run_info, flush_steps=10):
        self.flush_steps = flush_steps
        self.types = {}
        meta = {'mtd': {'scenario': scenario.name, 'scenario_yaml': scenario.text,
                        **{k: str(v) for k, v in run_info.items()}}}
        self.writer = BagWriter(path, metadata=meta)
        for topic, msg_type, profile in topics.graph(scenario.n_sensors):
            self.writer.add_topic(topic, msg_type, topics.qos_dict(profile))
            self.types[topic] = msg_type
        self.last_ns = 0
        self.last_flushed_step = 0

    def write_raw(self, topic, data, log_time_ns=None):
        if topic not in self.types:
            return
        if log_time_ns is None:
            log_time_ns = stamp_ns(topic, data)
        if log_time_ns is None:
            log_time_ns = self.last_ns
        self.last_ns = max(self.last_ns, log_time_ns)
        self.writer.write_serialized(topic, bytes(data), log_time_ns)
        step = self.last_ns // topics.STEP_NS
        if step - self.last_flushed_step >= self.flush_steps:
            self.writer.flush()
            self.last_flushed_step = step

    def write(self, topic, msg, log_time_ns=None):
        self.write_raw(topic, serialize_message(msg), log_time_ns)

    def add_metadata(self, name, data):
        self.writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def close(self):
        self.writer.close()
