"""MCAP recorder and reader for ROS 2 bags.

Files written here follow what rosbag2 (Jazzy) writes, so `ros2 bag play`,
Foxglove and `rosbags` accept them: header profile `ros2`, one `ros2msg`
schema per type holding the full .msg text with its dependencies, `cdr`
channels that carry a complete `offered_qos_profiles` YAML, and a
`rosbag2` metadata record with version-9 `serialized_metadata`.

rclpy is imported only for `rclpy.serialization` and the generated message
classes, so the module works without a running ROS graph (the evaluator node
and the in-process engine both use it).

Durability: a chunk reaches the file when it is full (`chunk_size`) or when
`BagWriter.flush` is called. A writer killed with SIGKILL leaves a file
without summary or footer; `read_bag` still yields every message from
the complete chunks and sets `truncated`.
"""

import collections
import io
import os
import re
import struct
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER as _MCAP_LIBRARY
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory

from . import cdr
from .topics import message_class, split_type

DEFAULT_CHUNK_SIZE = 1 << 20
'''Uncompressed bytes after which a chunk is closed even without flush().'''

PROFILE = 'ros2'
SCHEMA_ENCODING = 'ros2msg'
MESSAGE_ENCODING = 'cdr'
ROSBAG2_METADATA_VERSION = 9

_MAGIC = b'\x89MCAP0\r\n'
_FRAME = struct.Struct('<BQ')
_LIBRARY = f'mtd-bag; {_MCAP_LIBRARY}'


class BagError(Exception):
    """A file that is not a readable ROS 2 MCAP bag; the message is one line."""

    def __init__(self, message):
        super().__init__(' '.join(str(message).split()))


#: One message of a bag: `msg` is the decoded object, or the CDR bytes when read raw.
BagMessage = collections.namedtuple('BagMessage', 'topic msg_type log_time_ns msg')


# --- message definitions ---------------------------------------------------

# The same regexes and primitive set as rosbag2's message definition cache,
# so the schema text matches what `ros2 bag record` stores. 'wstring' is
# added: rosbag2 would look for a 'pkg/wstring' .msg and fail.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
    'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})
_SEPARATOR = '=' * 80


def _share_dirs(package):
    """Where a package's share/ may be: the ament index, then this Python's prefix.

    A pip-installed ROS is not an ament prefix unless AMENT_PREFIX_PATH says so,
    so sys.prefix/share is the fallback.
    """
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory(package)))
    except (ImportError, KeyError, OSError, ValueError):
        pass
    dirs.append(Path(sys.prefix) / 'share' / package)
    return dirs


def _msg_text(msg_type):
    package, name = split_type(msg_type)
    candidates = [d / 'msg' / f'{name}.msg' for d in _share_dirs(package)]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.read_bytes().decode('utf-8')
    raise ValueError(
        f'no .msg file for {msg_type}; looked at {", ".join(map(str, candidates))}')


def _dependencies(text, package):
    found = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        found.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return sorted(found)


def message_definition(msg_type):
    """Full ros2msg schema text for a type, built the way rosbag2 builds it.

    The type's .msg text, then for each dependency, depth-first in sorted
    order and without repeats: a newline, 80 '=', a newline, 'MSG: pkg/Type',
    a newline and that type's .msg text.
    """
    seen = set()

    def expand(type_name, depth):
        if depth <= 0:
            raise ValueError(f'message definition of {msg_type} nests too deeply')
        text = _msg_text(type_name)
        parts = [text]
        for dep in _dependencies(text, split_type(type_name)[0]):
            if dep not in seen:
                seen.add(dep)
                parts.append(f'\n{_SEPARATOR}\nMSG: {dep}\n')
                parts.append(expand(dep, depth - 1))
        return ''.join(parts)

    return expand(msg_type, 50)


# --- QoS ---------------------------------------------------------------------

#: RMW_DURATION_INFINITE, as rosbag2 records a Fast DDS publisher's default
#: deadline, lifespan and lease duration (and `mtd replay` reads it back as "unset").
INFINITE = (9223372036, 854775807)


def _duration(duration):
    """(sec, nsec) of a QoS duration; an unset one (0) is what Fast DDS offers for it: infinite."""
    ns = duration.nanoseconds
    return INFINITE if ns == 0 else divmod(ns, 1_000_000_000)


def _policy(policy, unset):
    """A policy's rosbag2 name; SYSTEM_DEFAULT is what Fast DDS offers for it."""
    return unset if policy.name == 'SYSTEM_DEFAULT' else policy.name.lower()


def qos_profiles_yaml(profile):
    """The `offered_qos_profiles` text of one publisher with this QoSProfile, as rosbag2 Jazzy dumps it.

    Key order, string enum names (metadata version 9) and layout follow
    rosbag2_storage's YAML encoder and yaml-cpp's Dump: no trailing newline.
    """
    lines = [
        f'- history: {_policy(profile.history, "keep_last")}',
        f'  depth: {profile.depth}',
        f'  reliability: {_policy(profile.reliability, "reliable")}',
        f'  durability: {_policy(profile.durability, "volatile")}',
    ]
    for key in ('deadline', 'lifespan'):
        sec, nsec = _duration(getattr(profile, key))
        lines += [f'  {key}:', f'    sec: {sec}', f'    nsec: {nsec}']
    lines.append(f'  liveliness: {_policy(profile.liveliness, "automatic")}')
    sec, nsec = _duration(profile.liveliness_lease_duration)
    lines += ['  liveliness_lease_duration:', f'    sec: {sec}', f'    nsec: {nsec}']
    lines.append(f'  avoid_ros_namespace_conventions: {str(profile.avoid_ros_namespace_conventions).lower()}')
    return '\n'.join(lines)


def _yaml_scalar(text):
    if re.fullmatch(r'[A-Za-z0-9_][A-Za-z0-9_.\-]*', text):
        return text
    return '"' + text.replace('\\', '\\\\').replace('"', '\\"') + '"'


def _rosbag2_serialized_metadata(file_name):
    """The record rosbag2 writes right after the header when it opens a file.

    rosbag2's MCAP reader takes the metadata version from this record; a
    'rosbag2' record without it makes the reader parse QoS as pre-Jazzy
    integers, which the string names above would break.
    """
    name = _yaml_scalar(file_name)
    distro = _yaml_scalar(os.environ.get('ROS_DISTRO') or 'jazzy')
    return '\n'.join([
        f'version: {ROSBAG2_METADATA_VERSION}',
        'storage_identifier: mcap',
        'duration:',
        '  nanoseconds: 0',
        'starting_time:',
        '  nanoseconds_since_epoch: 9223372036854775807',
        'message_count: 0',
        'topics_with_message_count:',
        '  []',
        'compression_format: ""',
        'compression_mode: ""',
        'relative_file_paths:',
        f'  - {name}',
        'files:',
        f'  - path: {name}',
        '    starting_time:',
        '      nanoseconds_since_epoch: 9223372036854775807',
        '    duration:',
        '      nanoseconds: 0',
        '    message_count: 0',
        'custom_data: ~',
        f'ros_distro: {distro}',
    ])


# --- writer ------------------------------------------------------------------

def _check_metadata(name, data):
    """`data` as the record holds it, its keys sorted: the same run gives the same bytes, however the map was built."""
    if not isinstance(name, str) or not name:
        raise ValueError(f'metadata name must be a non-empty str: {name!r}')
    if name == 'rosbag2':
        raise ValueError("metadata name 'rosbag2' is reserved for rosbag2's own record")
    if not isinstance(data, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
        raise ValueError(f'metadata {name!r} must map str to str')
    return dict(sorted(data.items()))


class _SpilledChunkIndexes:
    """The summary's chunk index, kept as serialized records in an unnamed file.

    mcap's Writer holds one ChunkIndex object (with a dict of every channel's
    message-index offset) per chunk until `finish()`, about 1.3 kB a chunk: a
    recorder that closes a chunk every 5 steps grew by some 250 bytes a step
    for the whole run. Serialized to disk they take no memory until `finish()`
    copies them into the summary. The file has no name, so a killed writer
    leaves nothing behind.
    """

    def __init__(self, directory):
        self._file = tempfile.TemporaryFile(dir=directory)
        self._count = 0

    def append(self, chunk_index):
        builder = RecordBuilder()
        chunk_index.write(builder)
        self._file.write(builder.end())
        self._count += 1

    def __iter__(self):
        """One item that writes every record: `finish()` calls `write` on each item."""
        return iter([self] if self._count else [])

    def write(self, builder):
        self._file.seek(0)
        while block := self._file.read(1 << 20):      # a block at a time: the summary itself is copy enough
            builder.write(block)

    def close(self):
        self._file.close()


def _spill_chunk_indexes(writer, directory):
    """Swap the Writer's in-memory chunk index list (mcap 1.6's `__chunk_indices`) for a spilled one."""
    name = '_Writer__chunk_indices'
    if getattr(writer, name, None) != []:
        raise RuntimeError(f'mcap {_MCAP_LIBRARY}: its Writer has no empty {name}; this bag writer needs mcap 1.6')
    spilled = _SpilledChunkIndexes(directory)
    setattr(writer, name, spilled)
    return spilled


class BagWriter:
    """Records ROS 2 messages into one MCAP file that rosbag2 can play.

    Messages go into chunks of at most `chunk_size` uncompressed bytes; a
    chunk is written when full or at `flush`, so the data a crash can
    lose is what was written since the last flush. Call flush about once per
    simulated second. Not thread-safe.

    Relies on `mcap.writer.Writer.flush()` (mcap 1.6), which ends the open
    chunk and flushes the stream: the public way to force a chunk out.
    """

    def __init__(self, path, chunk_size=DEFAULT_CHUNK_SIZE, metadata=None):
        if not isinstance(chunk_size, int) or chunk_size <= 0:
            raise ValueError(f'chunk_size must be a positive int: {chunk_size!r}')
        checked = [(n, _check_metadata(n, d)) for n, d in (metadata or {}).items()]
        self.path = Path(path)
        self._schema_ids = {}
        self._channels = {}
        self._sequences = {}
        self._closed = False
        self._file = open(self.path, 'wb')
        self._chunk_indexes = None
        try:
            self._writer = Writer(
                self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._chunk_indexes = _spill_chunk_indexes(self._writer, self.path.parent)
            self._writer.start(profile=PROFILE, library=_LIBRARY)
            self._writer.add_metadata(
                'rosbag2', {'serialized_metadata': _rosbag2_serialized_metadata(self.path.name)})
            for name, data in checked:
                self._writer.add_metadata(name, data)
            self.flush()
        except BaseException:
            self._file.close()
            if self._chunk_indexes is not None:
                self._chunk_indexes.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def _check_open(self):
        if self._closed:
            raise ValueError(f'bag {self.path} is closed')

    def add_topic(self, topic, msg_type, qos):
        """Register a topic of type 'pkg/msg/Type' whose publisher offers the QoSProfile `qos`."""
        self._check_open()
        if not isinstance(topic, str) or not topic.startswith('/'):
            raise ValueError(f'topic must be an absolute name: {topic!r}')
        if topic in self._channels:
            raise ValueError(f'topic {topic} is already registered')
        qos_yaml = qos_profiles_yaml(qos)
        cls = message_class(msg_type)
        schema_id = self._schema_ids.get(msg_type)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                msg_type, SCHEMA_ENCODING, message_definition(msg_type).encode())
            self._schema_ids[msg_type] = schema_id
        channel_id = self._writer.register_channel(
            topic, MESSAGE_ENCODING, schema_id, {'offered_qos_profiles': qos_yaml})
        self._channels[topic] = (channel_id, cls)
        self._sequences[channel_id] = 0

    def add_metadata(self, name, data):
        """Add a metadata record (e.g. results known only at the end of a run)."""
        self._check_open()
        self._writer.add_metadata(name, _check_metadata(name, data))

    def write(self, topic, msg, log_time_ns):
        """Serialise a message with rclpy, its padding zeroed (`cdr.serialize`), and add it at `log_time_ns`."""
        self._check_open()
        channel_id, cls = self._channel(topic)
        if not isinstance(msg, cls):
            raise TypeError(f'{topic} carries {cls.__module__}.{cls.__name__}, got {type(msg)!r}')
        self._add(channel_id, cdr.serialize(msg), log_time_ns)

    def write_serialized(self, topic, data, log_time_ns):
        """Add CDR bytes already in hand (e.g. from a raw subscription)."""
        self._check_open()
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f'serialized data must be bytes, got {type(data)!r}')
        channel_id, _ = self._channel(topic)
        self._add(channel_id, bytes(data), log_time_ns)

    def _channel(self, topic):
        try:
            return self._channels[topic]
        except KeyError:
            raise ValueError(f'topic {topic} was not added with add_topic()') from None

    def _add(self, channel_id, data, log_time_ns):
        if not isinstance(log_time_ns, int) or isinstance(log_time_ns, bool) or not (
                0 <= log_time_ns < 1 << 64):
            raise ValueError(f'log_time_ns must be an int in [0, 2**64): {log_time_ns!r}')
        sequence = self._sequences[channel_id]
        self._sequences[channel_id] = (sequence + 1) & 0xFFFFFFFF
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time_ns, data=data,
            publish_time=log_time_ns, sequence=sequence)

    def flush(self):
        """Write the open chunk and hand everything to the OS: what was written survives a SIGKILL."""
        self._check_open()
        self._writer.flush()

    def close(self):
        """Write the last chunk, the summary and the footer; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
            self._chunk_indexes.close()


# --- reader ------------------------------------------------------------------

_Layout = collections.namedtuple('_Layout', 'data_end finished metadata_frames')


class _BoundedView:
    """Read-only view of a file that ends at `limit`.

    Feeding mcap's StreamReader only whole records lets its normal EndOfFile
    mark the end of readable data instead of a half-read chunk.
    """

    def __init__(self, stream, limit):
        self._stream = stream
        self._limit = limit
        self.position = 0
        self.exhausted = False

    def read(self, size=-1):
        remaining = self._limit - self.position
        if size < 0 or size > remaining:
            size = remaining
        data = self._stream.read(size) if size > 0 else b''
        self.position += len(data)
        if not data:
            self.exhausted = True
        return data


def _parse(record_type, body):
    return record_type.read(ReadDataStream(io.BytesIO(body)))


def _scan_layout(stream, size, path):
    """Walk record frames without reading chunk data.

    Returns where the last complete record before the footer ends, whether
    footer and closing magic are intact, and where the metadata records are.
    Framing alone decides truncation; CRCs and decoding decide corruption.
    """
    stream.seek(0)
    magic = stream.read(len(_MAGIC))
    if magic != _MAGIC:
        if not magic:
            raise BagError(f'{path}: empty file, not an MCAP bag')
        if _MAGIC.startswith(magic):
            raise BagError(f'{path}: truncated inside the MCAP magic, nothing readable')
        raise BagError(f'{path}: not an MCAP file (starts with {magic[:8]!r})')
    position = data_end = len(_MAGIC)
    finished = False
    metadata_frames = []
    while True:
        frame = stream.read(_FRAME.size)
        if len(frame) < _FRAME.size:
            break
        opcode, length = _FRAME.unpack(frame)
        body_start = position + _FRAME.size
        end = body_start + length
        if opcode == 0 or end > size:
            break
        if position == len(_MAGIC):
            if opcode != Opcode.HEADER:
                raise BagError(f'{path}: MCAP data does not start with a header record')
            try:
                header = _parse(Header, stream.read(length))
            except Exception as exc:
                raise BagError(f'{path}: corrupted MCAP header: {type(exc).__name__}') from None
            if header.profile != PROFILE:
                raise BagError(
                    f'{path}: MCAP profile is {header.profile!r}, not {PROFILE!r}')
        if opcode == Opcode.FOOTER:
            stream.seek(end)
            finished = stream.read(len(_MAGIC)) == _MAGIC
            break
        if opcode == Opcode.METADATA:
            metadata_frames.append((body_start, length))
        position = data_end = end
        stream.seek(end)
    if data_end == len(_MAGIC):
        raise BagError(f'{path}: truncated before the MCAP header, nothing readable')
    if not finished and size > 2 * len(_MAGIC):
        stream.seek(size - len(_MAGIC))
        if stream.read(len(_MAGIC)) == _MAGIC:
            raise BagError(f'{path}: corrupted MCAP, record framing breaks at byte {data_end}')
    return _Layout(data_end, finished, metadata_frames)


def _open_layout(path):
    try:
        stream = open(path, 'rb')
    except OSError as exc:
        raise BagError(f'{path}: cannot open: {exc.strerror or exc}') from None
    try:
        size = os.fstat(stream.fileno()).st_size
        return stream, _scan_layout(stream, size, path)
    except BaseException:
        stream.close()
        raise


class BagReader:
    """Iterates a bag's messages in file order, tolerating a truncated file.

    The file's layout is checked on construction: a foreign or unreadable
    file raises `BagError` there. `truncated` is True when the
    footer is missing (e.g. the writer was killed); iteration then stops
    after the last complete chunk. Corrupted data raises BagError while
    iterating, after the messages before it were yielded.

    With `raw=True` each `msg` is the CDR payload (bytes) instead of an
    mcap_ros2 decoded object, for `rclpy.serialization.deserialize_message`.
    """

    def __init__(self, path, topics=None, raw=False):
        self.path = Path(path)
        self.topics = None if topics is None else frozenset(topics)
        self.raw = raw
        stream, layout = _open_layout(self.path)
        stream.close()
        self._data_end = layout.data_end
        self.truncated = not layout.finished

    def __iter__(self):
        with open(self.path, 'rb') as stream:
            yield from self._messages(stream)

    def _messages(self, stream):
        view = _BoundedView(stream, self._data_end)
        records = StreamReader(view, validate_crcs=True).records
        schemas = {}
        channels = {}
        decoders = {}
        factory = DecoderFactory()
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except EndOfFile:
                if view.exhausted and view.position == self._data_end:
                    return
                raise BagError(
                    f'{self.path}: corrupted MCAP, data ends early near byte {view.position}'
                ) from None
            except Exception as exc:
                raise BagError(
                    f'{self.path}: corrupted MCAP near byte {view.position}: '
                    f'{type(exc).__name__}: {exc}') from None
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                item = self._message(record, schemas, channels, decoders, factory)
                if item is not None:
                    yield item
            elif isinstance(record, DataEnd):
                return

    def _message(self, record, schemas, channels, decoders, factory):
        channel = channels.get(record.channel_id)
        if channel is None:
            raise BagError(f'{self.path}: message on unknown channel {record.channel_id}')
        if self.topics is not None and channel.topic not in self.topics:
            return None
        schema = schemas.get(channel.schema_id)
        if schema is None:
            raise BagError(f'{self.path}: channel {channel.topic} has no schema')
        if self.raw:
            return BagMessage(channel.topic, schema.name, record.log_time, record.data)
        decoder = decoders.get(channel.id)
        try:
            if decoder is None:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is None:
                    raise BagError(
                        f'{self.path}: {channel.topic} is {channel.message_encoding!r}/'
                        f'{schema.encoding!r}, not {MESSAGE_ENCODING}/{SCHEMA_ENCODING}')
                decoders[channel.id] = decoder
            msg = decoder(record.data)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(
                f'{self.path}: cannot decode {schema.name} on {channel.topic} at '
                f'{record.log_time}: {type(exc).__name__}: {exc}') from None
        return BagMessage(channel.topic, schema.name, record.log_time, msg)


def read_bag(path, topics=None, raw=False):
    """Messages of a bag as (topic, msg_type, log_time_ns, msg); see `BagReader`."""
    return BagReader(path, topics=topics, raw=raw)


def read_metadata(path):
    """All metadata records by name (a later record of the same name wins).

    Includes rosbag2's own 'rosbag2' record. Works on truncated files: the
    records are found by walking the file, not through the summary.
    """
    path = Path(path)
    stream, layout = _open_layout(path)
    result = {}
    with stream:
        for offset, length in layout.metadata_frames:
            stream.seek(offset)
            try:
                record = _parse(Metadata, stream.read(length))
            except Exception as exc:
                raise BagError(
                    f'{path}: corrupted metadata record at byte {offset}: '
                    f'{type(exc).__name__}: {exc}') from None
            result[record.name] = dict(record.metadata)
    return result
