"""One run, one MCAP bag: every topic of the graph, sim-time stamps, bounded loss.

Used by the evaluator node (raw CDR straight off the subscriptions, with
their seals opened) and by `mtd sim --bag` (messages built by the same
converters), so both write the same file. The evaluator logs by its own
view of sim time, the step of the ground truth it is recording, never by a
stamp a sender wrote. Chunks are closed every `flush_steps` steps, so a recorder
killed with SIGKILL loses the open chunk (0.5 s of sim time by default) and
what was still on its way to it: about 1 s in all.
"""

from mtd_interfaces import cdr, convert, topics
from mtd_interfaces.bag import BagWriter


class RunRecorder:
    def __init__(self, path, scenario, run_info, flush_steps=5):
        self.flush_steps = flush_steps
        self.types = {}
        meta = {'mtd': {'scenario': scenario.name, 'scenario_yaml': scenario.text,
                        **{k: str(v) for k, v in run_info.items()}}}
        self.writer = BagWriter(path, metadata=meta)
        for topic, msg_type, profile in topics.recorded_graph(scenario.n_sensors):
            self.writer.add_topic(topic, msg_type, profile)
            self.types[topic] = msg_type
        self.step = int(run_info.get('warmup', 0))
        self.last_flushed_step = self.step

    def write_step(self, topic, data, step=None):
        """A message of the run, logged at its step, at most one step after the ground truth being recorded.

        The ground truth's step moves the recorder's clock; the agents may
        already send messages of the step after it (they decide step t + 1
        while the record of t is on its way), never later ones. A message
        with no step is logged at that clock.
        """
        if topic == topics.TARGETS and step is not None:
            self.step = max(self.step, step)
        at = self.step if step is None else min(step, self.step + 1)
        self.write_raw(topic, data, at * topics.STEP_NS)

    def write_raw(self, topic, data, log_time_ns=None):
        if topic not in self.types:
            return
        if log_time_ns is None:
            log_time_ns = self.step * topics.STEP_NS
        self.writer.write_serialized(topic, bytes(data), log_time_ns)
        step = max(self.step, log_time_ns // topics.STEP_NS)
        if step - self.last_flushed_step >= self.flush_steps:
            self.writer.flush()
            self.last_flushed_step = step

    def write(self, topic, msg, log_time_ns=None):
        """A message object, or the serialized bytes the lockstep encoders return."""
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else cdr.serialize(msg)
        self.write_raw(topic, data, log_time_ns)

    def add_metadata(self, name, data):
        self.writer.add_metadata(name, {k: str(v) for k, v in data.items()})

    def close(self):
        self.writer.close()


class InProcessRecording:
    """`mtd sim --bag`: the bag a distributed run records, written from the in-process engine.

    Pass `on_step` to `engine.run_once`; every message is built by the same
    converters the nodes publish with, stamped with its step, so `mtd report`
    and `mtd replay` treat both kinds of bag alike.
    """

    def __init__(self, path, scenario, run_info, marker_period=10):
        self.scenario = scenario
        self.marker_period = marker_period
        self.recorder = RunRecorder(path, scenario, run_info)
        self.answered_last = ()
        self.first = run_info['warmup']
        self.total = run_info['warmup'] + run_info['steps']
        self.recorder.write(topics.OBSTACLES, convert.obstacles_marker(scenario.obstacles, self.first),
                            self.first * topics.STEP_NS)
        self._event(self.first, {'event': 'start', 'steps': self.total, 'sensors': scenario.n_sensors,
                        'live': list(range(scenario.n_sensors)), 'evaluator': True})

    def _event(self, step, event):
        self.recorder.write(topics.EVENTS, convert.event_msg(**event), step * topics.STEP_NS)

    def on_step(self, snap, commands, messages):
        t, rec = snap.step, self.recorder
        ns = t * topics.STEP_NS
        for topic, msg in convert.record_messages(snap, dict(enumerate(commands)), self.answered_last, self.scenario,
                                                  self.marker_period):
            rec.write(topic, msg, ns)
        for message in messages:
            rec.write(topics.PEERS, convert.peer_cloud(message), ns)
        rec.write(topics.HISTOGRAM, convert.histogram_msg(t, snap.detection_counts()), ns)
        self.answered_last = tuple(range(self.scenario.n_sensors))
        if t == self.total - 1:
            self._event(t, {'event': 'end', 'steps': self.total, 'dead': []})

    def close(self):
        self.recorder.add_metadata('mtd_summary', {'complete': True, 'dead': [], 'steps': self.total})
        self.recorder.close()
