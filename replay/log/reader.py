"""Read a stibvs MCAP log back: metadata, attachments, and the run's steps, streaming.

:func:`open_log` checks the file in one streaming pass (magic, ros2 profile, CRCs, where a
cut-off file stops; for a complete file whose data-section CRC and summary hold, without
decompressing the chunks but the last) and :meth:`LogReader.iter_steps` streams it, one
:class:`LoggedStep` per complete step. Whatever the bytes, only :class:`LogError` comes out;
a file cut after its header is read up to its last complete chunk and
:attr:`LogReader.truncated_at` says where it stops. A summary section that fails its CRC
or cannot be parsed, and bytes appended after the closing magic, are notes
(:attr:`LogReader.notes`): the data section is scanned in any case and is what counts.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, cast

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import (
    EndOfFile,
    InvalidMagic,
    RecordLengthLimitExceeded,
    UnsupportedCompressionError,
)
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from numpy.typing import ArrayLike, NDArray

from replay.errors import ForeignLogError, LogError, one_line, short_list
from replay.log import cdr
from replay.log import schema as s
from replay.log.image import ImageError, to_array
from replay.log.rosmsg import (
    ActuationMsg,
    CameraInfo,
    CertificateMsg,
    CompressedImage,
    EventMsg,
    FeaturesMsg,
    Image,
    JointState,
    OwnMsg,
    PlanMsg,
    StepMsg,
    TriggerMsg,
    TwistStamped,
)
from replay.log.rosmsg import Message as RosMessage
from replay.types import (
    HOLD_PHASES,
    Applied,
    Certificate,
    Decision,
    Event,
    Plan,
    StepRecord,
    TrackResult,
    TriggerTerms,
    Truth,
)

MAGIC = b"\x89MCAP0\r\n"
#: topics a step record does not use, not decoded by :meth:`LogReader.iter_steps` (the
#: poses are also in the step message; the compute timings are written for other tools)
UNREAD_TOPICS = frozenset({s.T_CAMERA_POSE, s.T_TARGET_POSE, s.T_COMPUTE})
ROS1_MAGIC = b"#ROSBAG V2.0\n"


@dataclass(frozen=True)
class LoggedStep:
    """One logged step: the frame as stored (not decoded) and the reconstructed record.

    ``image_format`` is ``"png"`` (or another CompressedImage format) or a raw encoding
    (``"bgr8"``, ``"mono8"``), ``""`` without a frame; ``width``/``height`` [px] are 0 when
    unknown. ``t_ns`` is simulation time [ns]. ``ahead``: what a reading process computed
    from the step (:class:`replay.log.reader_process.ReaderProcess`'s ``work``), else None.
    """

    k: int
    t_ns: int
    image_bytes: bytes | memoryview | None
    image_format: str
    width: int
    height: int
    record: StepRecord
    ahead: object = None


@dataclass
class _Stop:
    """Where a streaming pass stopped: ``truncated_at`` [byte offset] for a cut-off file;
    ``summary_fault``: why the summary section (after DataEnd) was not used; ``trailing``:
    bytes after the closing magic [bytes]."""

    truncated_at: int | None = None
    summary_fault: str | None = None
    trailing: int = 0


class _ExactReader:
    """A file wrapper whose short reads raise ``EndOfFile`` (mcap's stream returns them as is,
    so a cut inside a record would otherwise look like a corrupt record)."""

    def __init__(self, f: IO[bytes], size: int) -> None:
        self._f = f
        self._size = size

    def read(self, n: int = -1) -> bytes:
        if n > 0 and self._f.tell() + n > self._size:
            raise EndOfFile()  # never allocate for a length the file cannot hold
        data: bytes = self._f.read(n)
        if n > 0 and len(data) < n:
            raise EndOfFile()
        return data

    def tell(self) -> int:
        pos: int = self._f.tell()
        return pos


class CrcMismatch(Exception):
    """A chunk's bytes or the data section fail their CRC."""


#: the records a pass over the file reads, by opcode, each by mcap's own reader of that
#: record; the others (the index records, which a streaming pass has no use for, and
#: opcodes a newer writer may add) are skipped unparsed: mcap reads an index entry by
#: entry in Python, which would make the read of a log 1.3 to 1.5 times as slow
READ: Mapping[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda st, _: Header.read(st),
    Opcode.FOOTER: lambda st, _: Footer.read(st),
    Opcode.SCHEMA: lambda st, _: Schema.read(st),
    Opcode.CHANNEL: lambda st, _: Channel.read(st),
    Opcode.MESSAGE: Message.read,
    Opcode.CHUNK: lambda st, _: Chunk.read(st),
    Opcode.ATTACHMENT: lambda st, _: Attachment.read(st),
    Opcode.METADATA: lambda st, _: Metadata.read(st),
    Opcode.STATISTICS: lambda st, _: Statistics.read(st),
    Opcode.DATA_END: lambda st, _: DataEnd.read(st),
}


def _top_records(f: IO[bytes], size: int) -> Iterator[McapRecord]:
    """The top-level records of an MCAP file, from its opening magic to the closing one
    after the Footer (MCAP specification: each record an opcode byte, a uint64 length
    [bytes] and the body, which a reader of the record may not read to its end). The data
    section's CRC (the CRC of every byte before DataEnd) is checked at DataEnd; a length
    beyond ``size`` [bytes] raises :class:`RecordLengthLimitExceeded`."""
    stream = ReadDataStream(f, calculate_crc=True)
    magic = stream.read(len(MAGIC))
    if magic != MAGIC:
        raise InvalidMagic(magic)
    while True:
        crc = stream.checksum()
        opcode, length = stream.read1(), stream.read8()
        if length > size:
            raise RecordLengthLimitExceeded(opcode, length, size)
        start = stream.count
        read = READ.get(opcode)
        if read is None:
            stream.read(length)
            continue
        rec = read(stream, length)
        if isinstance(rec, DataEnd) and rec.data_section_crc not in (0, crc):
            raise CrcMismatch(f"data section CRC {rec.data_section_crc:#010x}, "
                              f"computed {crc:#010x}")
        rest = length - (stream.count - start)
        if rest > 0:
            stream.read(rest)
        yield rec
        if isinstance(rec, Footer):
            magic = stream.read(len(MAGIC))
            if magic != MAGIC:
                raise InvalidMagic(magic)
            return


def _chunk_record_len(c: Chunk) -> int:
    """Length of a Chunk record's body [bytes] (after the opcode and length fields)."""
    return 8 + 8 + 8 + 4 + 4 + len(c.compression.encode()) + 8 + len(c.data)


def _records(path: Path, size: int, complete: bool, stop: _Stop, split: bool = True,
             chunk_crcs: Mapping[int, int] | None = None) -> Iterator[tuple[int, McapRecord]]:
    """Every record of the file in order (chunks broken up), with the offset [bytes] of
    the end of the top-level record it came from. A cut-off file (no closing magic) ends
    quietly at its last complete record, with ``stop.truncated_at`` set. A fault after
    the DataEnd record (in the summary section, or its CRC) ends the pass with
    ``stop.summary_fault`` set: the data section, already read, is what counts. ``split``
    False yields the chunks whole (not decompressed). ``chunk_crcs``: the CRC of each
    chunk's compressed bytes by its offset, where :meth:`LogReader._scan_summary` took
    them (see :func:`_split_chunk`)."""
    try:
        f = open(path, "rb")  # noqa: SIM115 -- closed below, the generator may be dropped
    except OSError as err:
        raise LogError(f"{path}: cannot open: {err.strerror}") from err
    try:
        # the records are read through read() only, which _ExactReader has
        it = _top_records(cast(IO[bytes], _ExactReader(f, size)), size)
        last = len(MAGIC)
        summary_at: int | None = None  # where the summary section starts, after DataEnd
        footer: tuple[Footer, int] | None = None
        while True:
            try:
                rec = next(it)
            except StopIteration:
                break
            except Exception as err:
                cut = not complete and isinstance(err, EndOfFile | RecordLengthLimitExceeded)
                if summary_at is not None and not cut:  # the data section is whole: use it
                    stop.summary_fault = f"cannot be parsed after offset {last}: {_why(err)}"
                    return
                _data_fault(path, err, last, f.tell(), complete, stop)
                return
            end = f.tell()
            if isinstance(rec, DataEnd):
                summary_at = end
            elif isinstance(rec, Footer):
                footer = (rec, end)
            if isinstance(rec, Chunk) and split:
                start = end - 9 - _chunk_record_len(rec)
                crc = None if chunk_crcs is None else chunk_crcs.get(start)
                for r in _chunk_records(path, rec, start, crc):
                    yield end, r
            else:
                yield end, rec
            last = end
        stop.trailing = size - f.tell()
        if footer is not None and summary_at is not None:
            stop.summary_fault = _summary_crc_fault(f, footer[0], footer[1], summary_at)
    finally:
        f.close()


def _why(err: Exception) -> str:
    return str(err) or type(err).__name__


def _data_fault(path: Path, err: Exception, last: int, pos: int, complete: bool,
                stop: _Stop) -> None:
    """A fault reading the data section: a LogError, or for a cut-off file where it stops."""
    if isinstance(err, EndOfFile | RecordLengthLimitExceeded):
        if complete:
            why = str(err) or "runs past the end of the file"
            raise LogError(f"{path}: corrupt record after offset {last}: {why}") from err
        stop.truncated_at = last
        return
    if isinstance(err, CrcMismatch):
        raise LogError(f"{path}: CRC mismatch in the data section (ends at offset {pos})") from err
    raise LogError(  # any library fault is wrapped here
        f"{path}: corrupt record after offset {last}: {one_line(err)}"
    ) from err


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length [bytes]
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _decompress(rec: Chunk) -> bytes:
    """A chunk's records as bytes (the compressions of the MCAP specification)."""
    if rec.compression == "zstd":
        return zstandard.decompress(rec.data, rec.uncompressed_size)
    if rec.compression == "lz4":
        import lz4.frame  # mcap's dependency, as zstandard is; our writer uses zstd

        return cast(bytes, lz4.frame.decompress(rec.data))
    if rec.compression == "":
        return rec.data
    raise UnsupportedCompressionError(rec.compression)


def _split_chunk(rec: Chunk, compressed_crc: int | None = None) -> list[McapRecord]:
    """The records of one chunk, CRC checked: decompressed, then the records walked with
    ``struct`` over the bytes (mcap's ``breakup_chunk`` reads them field by field through
    a stream, most of a step's read time). A message's ``data`` is a view of the chunk (a
    frame is not copied); schemas and channels are read by mcap's own record readers.

    With ``compressed_crc`` (the CRC of the chunk's compressed bytes taken when the log
    was opened, in the pass that checked the data section's CRC over those bytes) the
    compressed bytes are checked against it instead of the decompressed ones against the
    chunk's own CRC: the same bytes the writer wrote, at a 25th of the cost for frames
    (a 640x480 frame: 12 kB compressed, 307 kB decompressed)."""
    if compressed_crc is not None:
        got = zlib.crc32(rec.data)
        if got != compressed_crc:
            raise CrcMismatch(f"compressed chunk CRC {compressed_crc:#010x}, computed {got:#010x}")
    raw = _decompress(rec)
    if compressed_crc is None and rec.uncompressed_crc not in (0, zlib.crc32(raw)):
        raise CrcMismatch(f"chunk CRC {rec.uncompressed_crc:#010x}")
    data, size = memoryview(raw), len(raw)
    out: list[McapRecord] = []
    pos, head, msg = 0, _RECORD_HEAD.size, _MESSAGE_HEAD.size
    while pos < size:
        op, length = _RECORD_HEAD.unpack_from(data, pos)
        body = pos + head
        end = body + length
        if end > size:
            raise EndOfFile()
        if op == Opcode.MESSAGE:
            ch, seq, log_time, pub = _MESSAGE_HEAD.unpack_from(data, body)
            view = cast(bytes, data[body + msg:end])  # read like bytes, never copied
            out.append(Message(channel_id=ch, log_time=log_time, data=view, publish_time=pub,
                               sequence=seq))
        elif op in (Opcode.CHANNEL, Opcode.SCHEMA):
            sub = ReadDataStream(io.BytesIO(data[body:end]))
            out.append(Channel.read(sub) if op == Opcode.CHANNEL else Schema.read(sub))
        pos = end
    return out


def _chunk_records(path: Path, rec: Chunk, start: int,
                   compressed_crc: int | None = None) -> list[McapRecord]:
    """The records of one chunk (starting at offset ``start`` [bytes]), CRC checked
    (:func:`_split_chunk`)."""
    try:
        return _split_chunk(rec, compressed_crc)
    except CrcMismatch as err:
        raise LogError(f"{path}: CRC mismatch in chunk at offset {start}") from err
    except Exception as err:
        raise LogError(
            f"{path}: corrupt chunk at offset {start}: {one_line(err)}"
        ) from err


def _summary_crc_fault(f: IO[bytes], footer: Footer, footer_end: int,
                       summary_at: int) -> str | None:
    """Why the summary section fails the footer's ``summary_crc``, or None (it passes, or
    the writer left it 0). The CRC covers the summary section and the footer up to the
    CRC field itself (MCAP specification, Footer record)."""
    if footer.summary_crc == 0:
        return None
    if footer.summary_start not in (0, summary_at):
        return f"is not where the footer says (offset {footer.summary_start}, not {summary_at})"
    f.seek(summary_at)
    got = zlib.crc32(f.read(footer_end - 4 - summary_at))
    if got != footer.summary_crc:
        return f"fails its CRC (footer {footer.summary_crc:#010x}, computed {got:#010x})"
    return None


class LogReader:
    """An opened, checked log. Build it with :func:`open_log`.

    ``meta``: the ``"stibvs"`` metadata (str -> str); ``attachments``: name -> bytes;
    ``topics``: topic -> (message type, message count); ``truncated_at``: byte offset where a
    cut-off file's valid part ends (None for a complete file); ``last_step``: k of the last
    complete step (None without steps) and ``last_t_ns`` its time [ns]; ``steps``: number of
    complete steps; ``notes``: what was recovered (a cut-off file, a corrupt summary
    section, bytes after the end), one line each.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.meta: dict[str, str] = {}
        self.attachments: dict[str, bytes] = {}
        self.topics: dict[str, tuple[str, int]] = {}
        self.truncated_at: int | None = None
        self.last_step: int | None = None
        self.last_t_ns = 0
        self.steps = 0
        self.notes: list[str] = []
        self.profile = ""
        self._size = 0
        self._complete = False
        self._channels: dict[int, tuple[str, str]] = {}  # id -> (topic, type)
        self._chunk_crcs: dict[int, int] = {}  # chunk offset -> CRC of its compressed bytes

    @property
    def scenario_text(self) -> str | None:
        """The scenario TOML the run used (metadata, else the ``scenario.toml`` attachment)."""
        if s.META_SCENARIO in self.meta:
            return self.meta[s.META_SCENARIO]
        data = self.attachments.get(s.ATTACH_SCENARIO)
        return None if data is None else data.decode("utf-8", errors="replace")

    def _err(self, what: str) -> LogError:
        return LogError(f"{self.path}: {what}")

    def _scan(self, quick: bool = True) -> None:
        """The checking pass of :func:`open_log` (records only; no CDR decoding but one):
        :meth:`_scan_summary` for a complete file whose CRCs and summary hold, else (or
        when it finds anything amiss) :meth:`_scan_data`, which says what is wrong."""
        if quick and self._complete and self._scan_summary():
            return
        self.meta, self.attachments, self._channels, self.steps = {}, {}, {}, 0
        self._scan_data()

    def _scan_summary(self) -> bool:
        """The fast check of a complete file: the top-level records with the data
        section's CRC (which covers the compressed chunks), the channels and counts from
        the summary section (its CRC checked), and only the last chunk decompressed (for
        the last step). False, with nothing to rely on, when anything is not as a
        complete, intact log has it (a CRC or summary fault, no statistics, messages
        outside chunks, bytes after the end): :meth:`_scan_data` then says what."""
        schemas: dict[int, str] = {}
        channels: list[Channel] = []
        stats: dict[int, int] | None = None
        last: tuple[Chunk, int] | None = None
        crcs: dict[int, int] = {}
        stop = _Stop()
        first, in_summary = True, False
        try:
            for end, rec in _records(self.path, self._size, True, stop, split=False):
                if isinstance(rec, DataEnd):
                    if rec.data_section_crc == 0:  # nothing checked the chunks' bytes
                        return False
                    in_summary = True
                elif first:
                    if not isinstance(rec, Header) or rec.profile != s.PROFILE:
                        return False
                    self.profile, first = rec.profile, False
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels.append(rec)
                elif isinstance(rec, Statistics):
                    stats = dict(rec.channel_message_counts)
                elif in_summary:
                    continue
                elif isinstance(rec, Chunk):
                    last = (rec, end - 9 - _chunk_record_len(rec))
                    crcs[last[1]] = zlib.crc32(rec.data)
                elif isinstance(rec, Metadata) and rec.name == s.METADATA_NAME:
                    self.meta.update({str(k): str(v) for k, v in rec.metadata.items()})
                elif isinstance(rec, Attachment):
                    self.attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Message):
                    return False
            if stats is None or stop.summary_fault or stop.trailing or stop.truncated_at:
                return False
            last_records = _chunk_records(self.path, *last) if last is not None else []
        except LogError:
            return False
        for ch in sorted(channels, key=lambda c: c.id):
            self._add_channel(ch, schemas)
        step_ids = [cid for cid, (t, _) in self._channels.items() if t == s.T_STEP]
        self.steps = sum(stats.get(cid, 0) for cid in step_ids)
        raw = [r.data for r in last_records if isinstance(r, Message) and r.channel_id in step_ids]
        if self.steps and not raw:
            return False
        self._chunk_crcs = crcs  # the data section's CRC held over these bytes
        self._finish_scan(stats, raw[-1] if raw else None)
        return True

    def _scan_data(self) -> None:
        """The full check: every record of the data section, every chunk decompressed and
        CRC checked; a cut-off file up to its last complete chunk."""
        schemas: dict[int, str] = {}
        counts: dict[int, int] = {}
        stats: dict[int, int] | None = None
        last_step_raw: bytes | None = None
        stop = _Stop()
        first = True
        in_summary = False  # after DataEnd only the Statistics record is used
        for _, rec in _records(self.path, self._size, self._complete, stop):
            if isinstance(rec, DataEnd):
                in_summary = True
            if in_summary:
                if isinstance(rec, Statistics):
                    stats = dict(rec.channel_message_counts)
                continue
            if first:
                if not isinstance(rec, Header):
                    raise self._err(f"first record is a {type(rec).__name__}, not a Header")
                if rec.profile != s.PROFILE:
                    raise ForeignLogError(
                        f"{self.path}: profile is '{rec.profile}', not '{s.PROFILE}'")
                self.profile = rec.profile
                first = False
            elif isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                ch = self._channels.get(rec.channel_id)
                if ch is not None and ch[0] == s.T_STEP:
                    last_step_raw = rec.data
                    self.steps += 1
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                self._add_channel(rec, schemas)
            elif isinstance(rec, Metadata) and rec.name == s.METADATA_NAME:
                self.meta.update({str(k): str(v) for k, v in rec.metadata.items()})
            elif isinstance(rec, Attachment):
                self.attachments[rec.name] = bytes(rec.data)
        if first:
            raise self._err("truncated before the end of the MCAP header")
        self.truncated_at = stop.truncated_at
        if stop.summary_fault is not None:
            stats = None
            self.notes.append(f"the summary section {stop.summary_fault}: ignored, the topics "
                              "and counts come from a scan of the data section")
        if stop.trailing > 0:
            self.notes.append(f"{stop.trailing} bytes after the closing magic (appended to the "
                              "file?): ignored")
        use = stats if stats is not None and self.truncated_at is None else counts
        self._finish_scan(use, last_step_raw)

    def _finish_scan(self, use: dict[int, int], last_step_raw: bytes | None) -> None:
        """What both scans end with: the format version, the topics with the message
        counts ``use``, the last step, the cut-off note."""
        version = self.meta.get(s.META_FORMAT)
        if version is not None and version != s.FORMAT_VERSION:
            raise self._err(f"log format version '{version}' is not supported (reads '1')")
        self.topics = {
            t: (typ, int(use.get(cid, 0))) for cid, (t, typ) in sorted(self._channels.items())
        }
        if last_step_raw is not None:
            last = cast(StepMsg, self._decode(s.T_STEP, last_step_raw, -1))
            self.last_step, self.last_t_ns = int(last.k), int(last.t_ns)
        if self.truncated_at is not None:
            self.notes.append(self.cut_note())

    def cut_note(self) -> str:
        """What a cut-off file keeps, in steps and seconds of the run."""
        if self.last_step is None:
            return "the log is cut off before its first complete chunk: no complete step"
        return (f"the log is cut off (no footer, a killed writer?): kept {self.steps} complete "
                f"step(s), up to step {self.last_step} at t = {self.last_t_ns / 1e9:.3f} s")

    def require_steps(self) -> None:
        """A :class:`LogError` unless the log has at least one complete step."""
        if self.steps:
            return
        if self.truncated_at is not None:
            raise self._err("cut off before its first complete chunk (a writer killed "
                            f"early?): no complete step in its {self._size} bytes")
        raise self._err("the log has no steps")

    def _add_channel(self, rec: Channel, schemas: dict[int, str]) -> None:
        typ = schemas.get(rec.schema_id, "")
        want = s.TOPICS.get(rec.topic)
        if want is not None and typ != want:
            raise self._err(f"topic {rec.topic} has type '{typ}', expected '{want}'")
        if want is not None and rec.message_encoding != s.MESSAGE_ENCODING:
            raise self._err(f"topic {rec.topic} has encoding '{rec.message_encoding}', not cdr")
        self._channels[rec.id] = (rec.topic, typ)

    def _decode(self, topic: str, data: bytes, log_time: int) -> RosMessage:
        """The message of ``topic`` (of the type :data:`schema.TOPICS` names): the frame,
        camera size and twists by :mod:`replay.log.cdr`, the rest by rosbags."""
        try:
            msgtype = s.TOPICS[topic]
            fast = cdr.decode(msgtype, data)
            if fast is not None:
                return cast(RosMessage, fast)
            return cast(RosMessage, s.typestore().deserialize_cdr(data, msgtype))
        except Exception as err:  # rosbags faults are wrapped here
            raise self._err(
                f"cannot decode a {topic} message at log time {log_time} ns: {err}"
            ) from err

    def iter_steps(self) -> Iterator[LoggedStep]:
        """Stream the complete steps in order (one pass over the file, chunk by chunk)."""
        buf: list[tuple[str, RosMessage]] = []
        stop = _Stop()
        for _, rec in _records(self.path, self._size, self._complete, stop,
                               chunk_crcs=self._chunk_crcs or None):
            if not isinstance(rec, Message):
                continue
            ch = self._channels.get(rec.channel_id)
            if ch is None or ch[0] not in s.TOPICS or ch[0] in UNREAD_TOPICS:
                continue
            msg = self._decode(ch[0], rec.data, rec.log_time)
            if ch[0] == s.T_STEP:
                yield self._build(cast(StepMsg, msg), buf)
                buf = []
            else:
                buf.append((ch[0], msg))

    def _build(self, st: StepMsg, buf: list[tuple[str, RosMessage]]) -> LoggedStep:
        try:
            return _build_step(st, buf)
        except LogError as err:
            raise self._err(str(err)) from err
        except (ValueError, TypeError, AttributeError, IndexError) as err:
            raise self._err(f"step {getattr(st, 'k', '?')}: inconsistent messages: {err}") from err


def _arr(x: ArrayLike) -> NDArray[np.float64]:
    return np.array(x, dtype=np.float64)


def _floats(x: Iterable[float]) -> tuple[float, ...]:
    if isinstance(x, np.ndarray) and x.dtype == np.float64:
        return tuple(x.tolist())  # Python floats of the same values, without a loop here
    return tuple(float(v) for v in x)


def _bools(x: Iterable[bool]) -> tuple[bool, ...]:
    if isinstance(x, np.ndarray) and x.dtype == np.bool_:
        return tuple(x.tolist())
    return tuple(bool(v) for v in x)


def _ints(x: Iterable[int]) -> tuple[int, ...]:
    if isinstance(x, np.ndarray) and x.dtype.kind == "i":
        return tuple(x.tolist())
    return tuple(int(v) for v in x)


def _twist(m: TwistStamped | cdr.Twist6) -> NDArray[np.float64]:
    if isinstance(m, cdr.Twist6):
        return np.array(m.vector, dtype=np.float64)
    lin, ang = m.twist.linear, m.twist.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=np.float64)


def _twists(m: ActuationMsg | None) -> NDArray[np.float64] | None:
    """The (m, 6) twists of an actuation message (absent in older logs and runs without
    ``trigger.actuation = "plant"``)."""
    return None if m is None else _arr(m.realised).reshape(int(m.horizon), 6)


def _certificate(m: CertificateMsg | None) -> Certificate | None:
    """The certificate of a certified trigger (absent in older logs and other policies)."""
    if m is None:
        return None
    return Certificate(phase=str(m.phase), bound=str(m.bound), error_px=float(m.error_px),
                       eps_trk=float(m.eps_trk), beta=_floats(m.beta), cf=_floats(m.cf),
                       xi=_floats(m.xi), margin=_floats(m.margin),
                       image_slack=_floats(m.image_slack), eps_hold=float(m.eps_hold),
                       model=str(m.model))


def _build_step(st: StepMsg, buf: list[tuple[str, RosMessage]]) -> LoggedStep:
    """The StepRecord of one step from its step message and the messages before it (each
    of its topic's type, :data:`schema.TOPICS`: the casts below say which)."""
    k = int(st.k)
    by: dict[str, list[RosMessage]] = {}
    for topic, msg in buf:
        own = msg.__msgtype__ in s.PROJECT_TYPES  # (CameraInfo.k is K)
        mk = int(cast(OwnMsg, msg).k) if own else k
        if mk != k:
            raise LogError(f"a {topic} message of step {mk} inside step {k}")
        by.setdefault(topic, []).append(msg)

    def one(topic: str) -> RosMessage | None:
        got = by.get(topic, [])
        if len(got) > 1:
            raise LogError(f"step {k}: {len(got)} messages on {topic}")
        return got[0] if got else None

    cmd = cast("TwistStamped | None", one(s.T_CMD))
    if cmd is None:
        raise LogError(f"step {k}: no {s.T_CMD} message")
    truth = None
    if st.has_truth:
        truth = Truth(
            features=_arr(st.true_features),
            depths=_arr(st.true_depths),
            t_wc=_arr(st.t_wc).reshape(4, 4),
            t_wt=_arr(st.t_wt).reshape(4, 4),
        )
    applied = None
    if st.has_applied:
        js = cast("JointState | None", one(s.T_JOINTS))
        ach = cast("TwistStamped | None", one(s.T_ACHIEVED))
        if st.has_achieved and ach is None:
            raise LogError(f"step {k}: no {s.T_ACHIEVED} message")
        applied = Applied(
            achieved=_twist(ach) if st.has_achieved and ach is not None else None,
            joint_names=tuple(str(n) for n in js.name) if js is not None else (),
            joint_positions=_arr(js.position) if js is not None and len(js.position) else None,
            joint_velocities=_arr(js.velocity) if js is not None and len(js.velocity) else None,
            power_w=float(st.power_w) if st.has_power else None,
        )
    track = measured = depths = None
    ft = cast("FeaturesMsg | None", one(s.T_FEATURES))
    if ft is not None:
        if ft.has_track:
            valid = _bools(ft.valid)
            track = TrackResult(_arr(ft.features), valid, str(ft.status), ft.ms, ft.cpu_ms)
        measured = _arr(ft.measured) if ft.has_measured else None
        depths = _arr(ft.depths) if ft.has_depths else None
    mo = cast("FeaturesMsg | None", one(s.T_MONITOR))
    monitor = None if mo is None else TrackResult(
        _arr(mo.features), _bools(mo.valid), str(mo.status), mo.ms, mo.cpu_ms)
    plan = None
    pm = cast("PlanMsg | None", one(s.T_PLAN))
    if pm is not None:
        n, m, ns = int(pm.horizon), int(pm.input_dim), int(pm.state_dim)
        plan = Plan(
            inputs=_arr(pm.inputs).reshape(n, m),
            states=_arr(pm.states).reshape(n + 1, ns),
            cost=float(pm.cost),
            cost_nominal=float(pm.cost_nominal),
            success=bool(pm.success),
            status=str(pm.status),
            iterations=int(pm.iterations),
            solve_ms=float(pm.solve_ms),
            cpu_ms=float(pm.cpu_ms),
            terminal_active=bool(pm.terminal_active),
            terminal_met=bool(pm.terminal_met),
            terminal_value=float(pm.terminal_value),
            fallback=str(pm.fallback),
            backend=str(pm.backend),
        )
    realised, rest, act_map, rate_map = (
        _twists(cast("ActuationMsg | None", one(t)))
        for t in (s.T_ACTUATION, s.T_ACTUATION_REST, s.T_ACTUATION_MAP, s.T_ACTUATION_RATES))
    decision = None
    tg = cast("TriggerMsg | None", one(s.T_TRIGGER))
    if tg is not None:
        terms = None
        if tg.has_terms:
            terms = TriggerTerms(
                d=_ints(tg.terms_d),
                l_q=_floats(tg.l_q),
                l_s=_floats(tg.l_s),
                l_p=_floats(tg.l_p),
                ce_term=_floats(tg.ce_term),
                rhs=_floats(tg.rhs),
                margin=_floats(tg.margin),
                holds=_bools(tg.holds),
            )
        cert = _certificate(cast("CertificateMsg | None", one(s.T_CERTIFICATE)))
        decision = Decision(
            int(tg.d),
            str(tg.policy),
            bool(tg.certified),
            int(tg.d_largest),
            int(tg.d_first),
            int(tg.ties),
            terms,
            hold=cert is not None and cert.phase in HOLD_PHASES,
            certificate=cert,
        )
    evs = cast("list[EventMsg]", by.get(s.T_EVENTS, []))
    events = tuple(Event.of(str(e.kind), str(e.detail) if e.has_detail else None) for e in evs)
    rec = StepRecord(
        k=k,
        t_ns=int(st.t_ns),
        triggered=bool(st.triggered),
        command=_twist(cmd),
        track=track,
        measured=measured,
        depths=depths,
        plan=plan,
        decision=decision,
        applied=applied,
        truth=truth,
        decode_ms=float(st.decode_ms),
        events=events,
        received=_twist(rcv) if (rcv := cast("TwistStamped | None", one(s.T_RECEIVED)))
        is not None else None,
        monitor=monitor,
        realised=realised,
        realised_rest=rest,
        actuation_map=act_map,
        rate_map=rate_map,
    )
    image: bytes | memoryview | None = None
    fmt, w, h = "", 0, 0
    info = cast("CameraInfo | None", one(s.T_CAMERA_INFO))
    if info is not None:
        w, h = int(info.width), int(info.height)
    png = cast("CompressedImage | None", one(s.T_IMAGE_PNG))
    raw = cast("Image | None", one(s.T_IMAGE_RAW))
    if png is not None:
        image, fmt = bytes(png.data), str(png.format)
    elif raw is not None:  # the decoded array's buffer, not a copy
        image, fmt, w, h = raw.data.data, str(raw.encoding), int(raw.width), int(raw.height)
    return LoggedStep(k, int(st.t_ns), image, fmt, w, h, rec)


def is_mcap(path: str | Path) -> bool:
    """Whether the file starts with the MCAP magic (False when it cannot be read)."""
    try:
        with open(path, "rb") as f:
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


#: what a bag given where a log is read needs
REPLAY_FIRST = ("a bag is replayed first (stibvs-replay {bag} -o trace.mcap) and the trace "
                "audited then (stibvs-verify audit trace.mcap)")
SQLITE_MAGIC = b"SQLite format 3\x00"


def folder_fault(p: Path) -> str:
    """Why a folder is not a log: what is read instead (its ``*.mcap`` files, or the
    replay of a ROS 2 bag folder)."""
    if (p / "metadata.yaml").is_file():
        return f"{p}: a ROS 2 bag folder: {REPLAY_FIRST.format(bag=p)}"
    logs = sorted(x.name for x in p.glob("*.mcap"))
    inside = f" ({p} has {short_list(logs)})" if logs else f" ({p} has no *.mcap file)"
    return (f"{p}: a folder; logs are files: our recordings and stibvs-replay -o traces "
            f"(*.mcap): pass them, e.g. {p}/*.mcap{inside}")


def open_log(path: str | Path, thorough: bool = False) -> LogReader:
    """Open and check a log; every fault is a one-line :class:`LogError` naming the file.
    ``thorough``: decompress and CRC-check every chunk even when the data section's CRC
    and the summary hold (the quick check of :meth:`LogReader._scan` is then skipped)."""
    p = Path(path)
    if p.is_dir():
        raise LogError(folder_fault(p))
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(len(MAGIC))
            f.seek(max(0, size - len(MAGIC)))
            tail = f.read(len(MAGIC))
    except FileNotFoundError as err:
        raise LogError(f"{p}: no such file") from err
    except OSError as err:
        raise LogError(f"{p}: cannot read: {err.strerror}") from err
    if size == 0:
        raise LogError(f"{p}: empty file")
    if head != MAGIC:
        if head == ROS1_MAGIC[: len(MAGIC)] and p.suffix == ".bag":
            raise LogError(f"{p}: a ROS 1 bag: {REPLAY_FIRST.format(bag=p)}")
        if head == ROS1_MAGIC[: len(MAGIC)]:
            raise LogError(f"{p}: a ROS 1 bag ({ROS1_MAGIC.decode().strip()}) named "
                           f"*{p.suffix}: rename it to *.bag")
        if head == SQLITE_MAGIC[: len(MAGIC)]:
            raise LogError(f"{p}: an SQLite file (a ROS 2 bag's storage): "
                           f"{REPLAY_FIRST.format(bag=p)}")
        if MAGIC.startswith(head):
            raise LogError(f"{p}: truncated inside the MCAP magic ({size} bytes)")
        raise LogError(f"{p}: not an MCAP file (bad magic)")
    r = LogReader(p)
    r._size = size
    r._complete = size >= 2 * len(MAGIC) and tail == MAGIC
    r._scan(quick=not thorough)
    return r


def decode_image(step: LoggedStep) -> NDArray[np.uint8] | None:
    """The frame of a step as a uint8 array (BGR or mono), or None if absent or undecodable
    (:func:`decode_step` says why)."""
    return decode_step(step)[0]


def decode_step(step: LoggedStep) -> tuple[NDArray[np.uint8] | None, str]:
    """The frame of a step (as :func:`decode_image`), or None and why
    (:func:`replay.log.image.to_array`'s message; "no frame" when the step has none)."""
    if not step.image_bytes:
        return None, "no frame"
    try:
        return to_array(step.image_bytes, step.image_format, step.width, step.height), ""
    except ImageError as err:
        return None, str(err)
