"""Serialized CDR for the lockstep messages, straight to and from numpy.

The world, the agents and the evaluator exchange a few hundred small
messages a second; turning each into Python message objects and back costs
more than everything else they do. These functions write and read the
bytes `rclpy.serialization` would for the two lockstep types (PointCloud2 in
the mtd row layout, and TwistStamped), except that alignment padding is
zero: rclpy leaves it uninitialised, so its bytes differ from process to
process there, and a reader compares the data around it only.
Anything that does not match the expected layout byte for byte goes the
slow, general way (deserialize_message), so a valid foreign message is
still understood and a malformed one is still refused.

Every other message mtd writes goes through `serialize`: rclpy's bytes
with the gaps zeroed, so the same message is the same bytes in a bag, on
the wire and under a seal.
"""

import struct

import numpy as np
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosidl_parser import definition as idl
from sensor_msgs.msg import PointCloud2, PointField

from mtd_core.packets import FRAME_ID, ROW_DTYPE, ROW_FIELDS

_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')
_SIZES = struct.Struct('<III')          # point_step, row_step, data length
_TWIST = struct.Struct('<6d')


def _empty_cloud():
    msg = PointCloud2()
    msg.header.frame_id = FRAME_ID
    msg.height, msg.width = 1, 0
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=1) for n, d, o in ROW_FIELDS]
    msg.point_step, msg.row_step, msg.is_dense = ROW_DTYPE.itemsize, 0, True
    return msg


def _field_table():
    """(bytes, data spans) of the field table and is_bigendian, with the alignment padding zeroed.

    rclpy's serializer leaves padding bytes uninitialised, so the table it
    writes differs from process to process in those bytes only; the spans
    are where the data is, which is all a reader may compare.
    """
    out, spans = bytearray(), []

    def put(data):
        spans.append((len(out), len(out) + len(data)))
        out.extend(data)

    def align(size):
        out.extend(b'\0' * (-len(out) % size))  # the table starts 4-aligned in the payload

    put(_U32.pack(len(ROW_FIELDS)))
    for name, datatype, offset in ROW_FIELDS:
        raw = name.encode() + b'\0'
        put(_U32.pack(len(raw)) + raw)
        align(4)
        put(_U32.pack(offset) + bytes([datatype]))
        align(4)
        put(_U32.pack(1))
    put(b'\0')                                  # is_bigendian = false
    align(4)
    return bytes(out), tuple(spans)


_CLOUD0 = serialize_message(_empty_cloud())
_SIZES_AT = len(_CLOUD0) - 13           # point_step, row_step, data length, then data, then is_dense
_HEAD = _CLOUD0[:4]
_FRAME = _CLOUD0[12:24]                 # frame_id and height = 1
_FIELDS, _FIELD_SPANS = _field_table()  # the field table and is_bigendian, padding zeroed
if len(_FIELDS) != _SIZES_AT - 28 or any(_CLOUD0[28 + a:28 + b] != _FIELDS[a:b] for a, b in _FIELD_SPANS):
    raise ImportError('mtd_interfaces.cdr: the PointCloud2 layout of this rclpy is not the one the fast path writes')


def _same_fields(data):
    """The field table of `data` is the mtd row layout, whatever its padding bytes hold.

    Writers leave the same padding in message after message, so each table
    found good is remembered (up to `_KNOWN_TABLES_MAX`, so junk cannot grow
    the set) and the next message's table is one lookup.
    """
    table = data[28:_SIZES_AT]
    if table in _known_tables:
        return True
    good = all(table[a:b] == _FIELDS[a:b] for a, b in _FIELD_SPANS)
    if good and len(_known_tables) < _KNOWN_TABLES_MAX:
        _known_tables.add(table)
    return good


_known_tables = set()
_KNOWN_TABLES_MAX = 64


#: Where a header stamp (int32 sec, uint32 nanosec) sits: a message's own header
#: right after the 4-byte encapsulation; a MarkerArray's first marker after the
#: sequence length.
STAMP_AT = 4
FIRST_MARKER_STAMP_AT = 8


def read_stamp_ns(data, offset=STAMP_AT):
    """The stamp at `offset` of CDR bytes in nanoseconds, or None if there is none or it is not a time."""
    try:
        sec, nsec = _STAMP.unpack_from(data, offset)
    except struct.error:
        return None
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


def cloud_size(n_rows):
    """len(encode_cloud(rows, ...)) of `n_rows` rows, without building them."""
    return len(_CLOUD0) + n_rows * ROW_DTYPE.itemsize


def encode_cloud(rows, sec, nanosec):
    """PointCloud2 bytes of structured `rows` (ROW_DTYPE) stamped sec.nanosec."""
    n = len(rows)
    size = n * ROW_DTYPE.itemsize
    return b''.join((_HEAD, _STAMP.pack(sec, nanosec), _FRAME, _U32.pack(n), _FIELDS,
                     _SIZES.pack(ROW_DTYPE.itemsize, size, size), rows.tobytes(), b'\x01'))


def _cloud_span(data):
    """(sec, nanosec, width, where the rows start) of PointCloud2 bytes in the row layout, or None if it differs."""
    if len(data) < len(_CLOUD0) or data[:4] != _HEAD or data[12:24] != _FRAME or not _same_fields(data):
        return None
    (width,) = _U32.unpack_from(data, 24)
    point_step, row_step, size = _SIZES.unpack_from(data, _SIZES_AT)
    expected = width * ROW_DTYPE.itemsize
    # Fast DDS pads some deliveries with zeros to a multiple of 4 bytes (auth._tag): up to 3 trailing zeros.
    padding = len(data) - len(_CLOUD0) - expected
    if point_step != ROW_DTYPE.itemsize or row_step != expected or size != expected \
            or not 0 <= padding < 4 or data[len(data) - padding:] != bytes(padding):
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec, nanosec, width, _SIZES_AT + 12


def decode_cloud(data):
    """(sec, nanosec, rows) of PointCloud2 bytes in the row layout, or None if the layout differs."""
    data = bytes(data)
    span = _cloud_span(data)
    if span is None:
        return None
    sec, nanosec, width, start = span
    return sec, nanosec, np.frombuffer(data, dtype=ROW_DTYPE, count=width, offset=start)


def decode_cloud_items(data):
    """(sec, nanosec, rows as (kind, id, x, y, vx, vy) tuples, their x, y, vx, vy as an (n, 4) view), or None.

    The tuples are what `rows.tolist()` of `decode_cloud` gives, read
    straight from the bytes: a lockstep message holds a few dozen rows,
    and Python reads that many faster than numpy builds and walks them.
    """
    data = bytes(data)
    span = _cloud_span(data)
    if span is None:
        return None
    sec, nanosec, width, start = span
    items = list(_ROW.iter_unpack(memoryview(data)[start:start + width * _ROW.size]))
    values = np.ndarray((width, 4), '<f8', buffer=data, offset=start + 8, strides=(_ROW.size, 8)) if width else _NO_VALUES
    return sec, nanosec, items, values


_ROW = struct.Struct('<ii4d')
_NO_VALUES = np.zeros((0, 4))
if ROW_DTYPE.itemsize != _ROW.size or [ROW_DTYPE.fields[n][1] for n in ROW_DTYPE.names] != [0, 4, 8, 16, 24, 32]:
    raise ImportError('mtd_interfaces.cdr: the row layout is not (int32 kind, int32 id, 4 float64)')


def slow_cloud(data):
    """The general path: any PointCloud2 bytes as a message object (raises ValueError if not one)."""
    try:
        return deserialize_message(bytes(data), PointCloud2)
    except Exception as exc:  # the C deserializer raises several types on garbage
        raise ValueError(f'not a PointCloud2: {exc}') from None


def encode_twist(sec, nanosec, frame_id, linear_x, linear_y):
    """TwistStamped bytes with only linear x and y set."""
    frame = frame_id.encode() + b'\0'
    head = _HEAD + _STAMP.pack(sec, nanosec) + _U32.pack(len(frame)) + frame
    pad = (-(len(head) - 4)) % 8
    return head + b'\0' * pad + _TWIST.pack(linear_x, linear_y, 0.0, 0.0, 0.0, 0.0)


def decode_twist(data):
    """(sec, nanosec, (lx, ly, lz, ax, ay, az)) of TwistStamped bytes."""
    data = bytes(data)
    if len(data) >= 16 and data[:4] == _HEAD:
        (length,) = _U32.unpack_from(data, 12)
        start = 16 + length
        start += (-(start - 4)) % 8
        if 0 < length < 256 and len(data) == start + _TWIST.size and data[16 + length - 1] == 0:
            sec, nanosec = _STAMP.unpack_from(data, 4)
            return sec, nanosec, _TWIST.unpack_from(data, start)
    try:
        msg = deserialize_message(data, TwistStamped)
    except Exception as exc:  # the C deserializer raises several types on garbage
        raise ValueError(f'not a TwistStamped: {exc}') from None
    t = msg.twist
    return (msg.header.stamp.sec, msg.header.stamp.nanosec,
            (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z))


# --- zeroed padding for any message rclpy serializes ------------------------------------------------------------------

#: Bytes of each rosidl basic type in CDR: its size and its alignment.
_BASIC_SIZES = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'int16': 2, 'uint16': 2,
                'int32': 4, 'uint32': 4, 'float': 4, 'int64': 8, 'uint64': 8, 'double': 8}


class _Fixed:
    """A run of `size` bytes that starts `align`-aligned and holds no padding of its own (a number, a flat struct)."""

    __slots__ = ('align', 'size')

    def __init__(self, align, size):
        self.align, self.size = align, size


class _String:
    __slots__ = ()


class _Sequence:
    __slots__ = ('element',)

    def __init__(self, element):
        self.element = element


class _Struct:
    __slots__ = ('fields',)

    def __init__(self, fields):
        self.fields = fields


_STRING = _String()
_layouts = {}


def _layout_of(rosidl_type):
    """The layout of one rosidl type (rosidl_parser.definition), a nested message's built once."""
    if isinstance(rosidl_type, idl.BasicType):
        size = _BASIC_SIZES.get(rosidl_type.typename)
        if size is None:
            raise ValueError(f'CDR type {rosidl_type.typename} is not one mtd writes')
        return _Fixed(size, size)
    if isinstance(rosidl_type, idl.AbstractWString):
        raise ValueError('CDR wstrings are not a type mtd writes')
    if isinstance(rosidl_type, idl.AbstractString):
        return _STRING
    if isinstance(rosidl_type, idl.NamespacedType):
        module = __import__('.'.join(rosidl_type.namespaces), fromlist=[rosidl_type.name])
        return message_layout(getattr(module, rosidl_type.name))
    if isinstance(rosidl_type, idl.AbstractSequence):
        return _Sequence(_layout_of(rosidl_type.value_type))
    if isinstance(rosidl_type, idl.Array):
        element = _layout_of(rosidl_type.value_type)
        if isinstance(element, _Fixed) and element.size % element.align == 0:
            return _Fixed(element.align, element.size * rosidl_type.size)
        return _Struct([element] * rosidl_type.size)
    raise ValueError(f'CDR type {type(rosidl_type).__name__} is not one mtd writes')


def message_layout(cls):
    """The CDR layout of a message class: a `_Struct` of its fields, or `_Fixed` if it is one flat run of numbers.

    A flat struct (Point, Pose, ColorRGBA, Time) is written without a gap
    when it starts aligned to its first field, and its size keeps the next
    one of a sequence aligned the same: a sequence of them is skipped whole.
    """
    layout = _layouts.get(cls)
    if layout is None:
        fields = [_layout_of(t) for t in cls.SLOT_TYPES]
        layout = _Struct(fields)
        if fields and all(isinstance(f, _Fixed) for f in fields):
            at, align = 0, fields[0].align
            for f in fields:
                if at % f.align or f.align > align:
                    break
                at += f.size
            else:
                if at % align == 0:
                    layout = _Fixed(align, at)
        _layouts[cls] = layout
    return layout


def zero_padding(data, cls):
    """The CDR bytes `data` of a message of class `cls` with every alignment gap set to zero.

    rclpy's serializer skips the gaps without writing them, so they hold
    whatever its buffer held: the same message serializes to different
    bytes from one process, or one call, to the next. Its length is its
    size estimate, which aligns an empty sequence of numbers as if it held
    some: up to 8 bytes past the data for each such sequence, zeroed too.
    The data is left as it is; ValueError if the bytes do not have the
    type's layout.
    """
    out = bytearray(data)
    if out[:4] != _HEAD:
        raise ValueError('not little-endian CDR')
    walk = _Walk(out)
    try:
        end = walk.zero(4, message_layout(cls))
    except (struct.error, IndexError):
        end = -1
    if not 0 <= len(out) - end <= 8 * walk.empty:
        raise ValueError(f'{len(out)} bytes are not a {cls.__name__} in CDR')
    out[end:] = bytes(len(out) - end)
    return bytes(out)


class _Walk:
    """One pass over CDR bytes: each gap zeroed, the empty sequences of numbers counted."""

    def __init__(self, out):
        self.out, self.empty = out, 0

    def align(self, at, align):
        """Where `at` moves to for `align` (offsets count from after the 4-byte encapsulation), its gap zeroed."""
        gap = -(at - 4) % align
        if gap:
            self.out[at:at + gap] = bytes(gap)
        return at + gap

    def zero(self, at, layout):
        if isinstance(layout, _Fixed):
            return self.align(at, layout.align) + layout.size
        if isinstance(layout, _Struct):
            for field in layout.fields:
                at = self.zero(at, field)
            return at
        at = self.align(at, 4)
        (count,) = _U32.unpack_from(self.out, at)
        at += 4
        if isinstance(layout, _String):
            return at + count
        element = layout.element
        if count > len(self.out):
            raise IndexError('a sequence longer than the message')
        if isinstance(element, _Fixed):
            if count == 0:
                self.empty += 1
                return at
            return self.align(at, element.align) + count * element.size
        for _ in range(count):
            at = self.zero(at, element)
        return at


def serialize(msg):
    """rclpy's CDR bytes of `msg` with the alignment gaps zeroed: the same message gives the same bytes."""
    return zero_padding(serialize_message(msg), type(msg))
