"""Sealed lockstep messages: who sent a message, under the run's secret key.

Without DDS Security nothing tells a reader which writer a sample came from
(Jazzy's rclpy `MessageInfo` carries no publisher GID), so the proof travels
in the message. Every lockstep message carries a *seal*, `SENDER#TAG`, where
TAG is HMAC-SHA256 under the run key, truncated to 128 bits, over the topic,
the sender and the serialized message without its seal. The message's step
is in what the tag covers (the header stamp, or a histogram's data[0]).

The seal sits where every tool still decodes the message as its type:
appended to a string field the run's logic does not read for meaning (a
header's frame_id, a histogram's dimension label) or, for a JSON event, as
one more JSON member. Opening a sealed message gives back the exact bytes
that were sealed, so the recorder writes the same bytes as the in-process
engine and a bag never holds a key's tags.
"""

import collections
import hashlib
import hmac
import os
import re
import struct
import time
from pathlib import Path

from . import topics

MIN_KEY_BYTES = 16
MAX_KEY_BYTES = 4096
TAG_BYTES = 16

_U32 = struct.Struct('<I')
_SEAL = re.compile(r'^(.*)#([a-z][a-z0-9_]{0,31})#([0-9a-f]{32})#{0,7}$', re.DOTALL)
_EVENT_SEAL = re.compile(r', "seal": "([a-z][a-z0-9_]{0,31})#([0-9a-f]{32})"\}$')

#: Where the string that carries the seal starts in a message's CDR bytes.
HEADER_FRAME_AT = 12            # a stamped message's header.frame_id (after encapsulation and stamp)
FIRST_LABEL_AT = 8              # a MultiArray's layout.dim[0].label (after encapsulation and dim count)

#: Why a reader drops a message: the kinds the counters and the summary use.
BAD_SEAL, WRONG_SENDER, MALFORMED, STALE = 'bad seal', 'wrong sender', 'malformed', 'stale'


class RunKeyError(ValueError):
    """A run key file that cannot be used; one line for the user."""


class SealError(ValueError):
    """A message without a valid seal, or sealed by someone the topic does not allow."""

    def __init__(self, kind, detail, sender='?'):
        super().__init__(detail)
        self.kind, self.sender = kind, sender


def new_key():
    return os.urandom(32)


def write_key_file(path, key=None):
    """A fresh key file only its owner may read; returns the path."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, 'wb') as f:
        f.write(key or new_key())
    return path


def read_key_file(path):
    """The key bytes of a key file: any file of 16 to 4096 bytes, its bytes are the key."""
    if not path:
        raise RunKeyError('no run key file: every node of a run needs one (make one with '
                        '`head -c 32 /dev/urandom > run.key`, pass run_key_file:=run.key)')
    try:
        with open(path, 'rb') as f:
            key = f.read(MAX_KEY_BYTES + 1)
    except OSError as exc:
        raise RunKeyError(f'run key file {path}: {exc.strerror}') from None
    if not MIN_KEY_BYTES <= len(key) <= MAX_KEY_BYTES:
        raise RunKeyError(f'run key file {path}: holds {len(key)} bytes, a key is {MIN_KEY_BYTES} to {MAX_KEY_BYTES}')
    return key


def _tag(key, topic, sender, payload):
    """The tag of a payload as DDS may deliver it: padded with zeros to a multiple of 4 bytes.

    Fast DDS pads a serialized payload to 4 bytes on some paths and not on
    others, without saying so in the encapsulation header; the tag covers
    the padded form, so a message verifies either way. One-shot
    `hmac.digest` (OpenSSL's), not an `hmac.new` object: a few hundred a
    step, at about half the cost each.
    """
    message = b''.join((topic.encode(), b'\0', sender.encode(), b'\0', payload, b'\0' * (-len(payload) % 4)))
    return hmac.digest(key, message, hashlib.sha256).hex()[:2 * TAG_BYTES]


def _string_at(data, at):
    """(text, end) of the CDR string whose length field is at `at`; ValueError if there is none."""
    try:
        (length,) = _U32.unpack_from(data, at)
    except struct.error:
        raise ValueError('too short for its type') from None
    end = at + 4 + length
    if length == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError('holds no valid string where the seal belongs')
    try:
        return data[at + 4:end - 1].decode(), end
    except UnicodeDecodeError:
        raise ValueError('holds a string that is not UTF-8') from None


def _replace_string(data, at, end, text):
    raw = text.encode() + b'\0'
    return b''.join((data[:at], _U32.pack(len(raw)), raw, data[end:]))


class RunKey:
    """Seals and opens the messages of one run."""

    def __init__(self, key):
        if len(key) < MIN_KEY_BYTES:
            raise RunKeyError(f'a run key is at least {MIN_KEY_BYTES} bytes')
        self._key = bytes(key)

    @classmethod
    def from_file(cls, path):
        return cls(read_key_file(path))

    def seal(self, data, topic, sender, at=HEADER_FRAME_AT):
        """CDR bytes with the seal appended to the string at offset `at`.

        The seal is padded with '#' to a length that keeps every later field
        where CDR alignment (at most 8) puts it, so the bytes after the
        string move by a multiple of 8 and stay valid as they are.
        """
        data = bytes(data)
        text, end = _string_at(data, at)
        seal = f'{text}#{sender}#{_tag(self._key, topic, sender, data)}'
        seal += '#' * ((len(text) - len(seal)) % 8)
        return _replace_string(data, at, end, seal)

    def open(self, data, topic, at=HEADER_FRAME_AT, sender=None):
        """(sender, bytes as sealed) of sealed CDR bytes; SealError if the seal is missing, forged or not `sender`'s."""
        data = bytes(data)
        try:
            text, end = _string_at(data, at)
        except ValueError as exc:
            raise SealError(MALFORMED, str(exc)) from None
        match = _SEAL.match(text)
        if not match:
            raise SealError(BAD_SEAL, 'carries no seal')
        plain, claimed, tag = match.groups()
        if sender is not None and claimed != sender:
            raise SealError(WRONG_SENDER, f'sealed by {claimed}, not {sender}', claimed)
        inner = _replace_string(data, at, end, plain)
        if not hmac.compare_digest(tag, _tag(self._key, topic, claimed, inner)):
            raise SealError(BAD_SEAL, f'claims {claimed}, but its seal does not verify under the run key', claimed)
        return claimed, inner

    def seal_event(self, text, sender='world', topic=topics.EVENTS):
        """A JSON object's text with one more member, "seal", last."""
        if not text.endswith('}'):
            raise ValueError('an event is a JSON object')
        tag = _tag(self._key, topic, sender, text.encode())
        return f'{text[:-1]}, "seal": "{sender}#{tag}"}}'

    def open_event(self, text, sender='world', topic=topics.EVENTS):
        """The JSON text as sealed; SealError if the seal is missing, forged or not `sender`'s (None: anyone's).

        With sender None, the claimed sender is the caller's to check: `open_event_from`.
        """
        return self.open_event_from(text, sender, topic)[1]

    def open_event_from(self, text, sender=None, topic=topics.EVENTS):
        """(claimed sender, JSON text as sealed) of a sealed JSON object."""
        match = _EVENT_SEAL.search(text)
        if not match:
            raise SealError(BAD_SEAL, 'carries no seal')
        claimed, tag = match.groups()
        if sender is not None and claimed != sender:
            raise SealError(WRONG_SENDER, f'sealed by {claimed}, not {sender}', claimed)
        inner = text[:match.start()] + '}'
        if not hmac.compare_digest(tag, _tag(self._key, topic, claimed, inner.encode())):
            raise SealError(BAD_SEAL, f'claims {claimed}, but its seal does not verify under the run key', claimed)
        return claimed, inner


#: Seconds between two log lines of a node about the messages it drops.
DROP_LOG_PERIOD_S = 5.0


class DropCounter:
    """Messages a node dropped, per (topic, claimed writer, kind): what the summary and the bag report.

    It logs at most one line every DROP_LOG_PERIOD_S, and decides so itself:
    rclpy's own throttle looks up its caller's frame on every call (1.5 ms
    each, measured), which under a stranger's flood of a few hundred junk
    messages a second left the agents no time to answer.
    """

    def __init__(self, logger=None):
        self.counts = collections.Counter()
        self.logger = logger
        self.logged_at = -DROP_LOG_PERIOD_S

    def add(self, topic, writer, kind, detail=''):
        self.counts[(topic, writer, kind)] += 1
        now = time.monotonic()
        if self.logger is not None and now - self.logged_at >= DROP_LOG_PERIOD_S:
            self.logged_at = now
            self.logger.warning(f'dropped a message on {topic} ({kind}): {detail}')

    def rows(self):
        return [{'topic': t, 'writer': w, 'kind': k, 'count': n} for (t, w, k), n in sorted(self.counts.items())]


def sensor_name(sensor_id):
    """The sender name of sensor i's messages (its commands and peer messages)."""
    return f'sensor_{sensor_id}'


WORLD = 'world'
EVALUATOR = 'evaluator'
